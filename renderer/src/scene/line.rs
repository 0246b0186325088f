//! Straight lines through aggregated strands: what each root of a line with a strand's wall does
//! to the light along it, decided from that root and the line's origin alone.
//!
//! Light goes straight through an aggregated strand with probability A_d (its direct transport,
//! [`direct_transmission`](bcsdf::aggregated::direct_transmission), stored per segment) per full
//! crossing. A line is a ray from a scattering vertex (or the camera) together with the
//! pass-throughs that continue it. Each of its roots with a segment's wall is, in order of the
//! rules below:
//! - **skipped** when it belongs to the fiber the line leaves from (its [`Skip`]);
//! - **opaque** on a single fiber;
//! - **inside the strand** when it lies within another segment of the same strand (a joint of two
//!   segments, or the short fat segments of a coarse aggregate): no wall of the strand, so it
//!   passes, and the line does not stop there;
//! - **an entry**, facing the line: A_d;
//! - **the far wall** of a strand the line entered, through the same segment or, when the line's
//!   origin is outside the strand, through any other: passes (the entry's A_d was for the chord);
//! - **a partial crossing** out of a strand the line started in: A_d^c with c the distance from
//!   the line's previous stop (its origin, or the last wall it passed) over the mean chord
//!   ([`exit_crossing`]).
//!
//! Only partial crossings depend on other roots (the previous stop), and only on those nearer.
//! So a query decides every other root in whatever order a traversal meets it, keeps the
//! partial crossings aside ([`LineStops`]), and decides them in order once the traversal has
//! seen everything nearer: a shadow ray in one any-hit traversal
//! ([`Scene::transmittance_walk`]), a path in one closest-hit query, with the same product of
//! pass probabilities as walls decided one after the other (docs/lod.md, "Crossings along a
//! line").

use super::query::Prim;
use super::{Hit, Scene, Skip};
use crate::geometry::{FiberHit, Ray};
use crate::lod::{crossing_transmission, exit_crossing};

/// What one root of a line with a fiber's wall does to the light along the line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Crossing {
    /// Not there for this line: the fiber it leaves from.
    Skipped,
    /// Stops the light: a single fiber (or a surface).
    Opaque,
    /// Inside another segment of its strand: no wall (it passes, and the line does not stop
    /// there).
    Inside,
    /// Lets the light through with this probability: A_d at an entry, 1 at a far wall.
    Pass(f64),
    /// Out of a strand the line started in: A_d^c, with c from the distance to the line's previous
    /// stop ([`Crossing::partial_pass`]).
    Partial { a_d: f64, radius: f64, along: f64 },
}

impl Crossing {
    /// The pass probability of a partial crossing at `t` along a line whose previous stop (its
    /// origin, or the last wall it passed) was at `last_stop`.
    pub fn partial_pass(a_d: f64, radius: f64, along: f64, t: f64, last_stop: f64) -> f64 {
        crossing_transmission(a_d, exit_crossing(t - last_stop, radius, along))
    }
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
        let (n, _) = self.aggregate_of(strand, seg as u32);
        if n <= 1 {
            return Crossing::Opaque;
        }
        let d = line.ray.d;
        if self.strands.inside_near(seg, line.ray.at(h.t), true) {
            return Crossing::Inside;
        }
        let a_d = self.strands.a_d(seg as u32);
        if h.normal.dot(d) <= 0.0 {
            return Crossing::Pass(a_d);
        }
        // (An earlier inward wall of this segment is an entry only if it is a wall of the strand:
        // a line that started inside the strand crosses its own segments' walls inside it.)
        if other.is_some_and(|o| o.t > 0.0 && o.t < h.t && o.normal.dot(d) < 0.0 && !skipped(o.t) && !self.strands.inside_near(seg, line.ray.at(o.t), true)) {
            return Crossing::Pass(1.0);
        }
        // Did the line start inside the strand? Probe just after its origin: the origin of a line
        // that leaves a strand's wall lies on that wall.
        let radius = self.strands.segments[seg].radius_at(h.v);
        let probe = line.ray.at((0.5 * h.t).min(1e-3 * radius));
        if self.strands.inside_near(seg, probe, false) {
            Crossing::Partial { a_d, radius, along: d.dot(h.tangent) }
        } else {
            Crossing::Pass(1.0)
        }
    }

    /// The roots of `ray` with segment `i` that the line rules can decide, for a line that leaves
    /// as `skip` says: none of the segment it leaves, and of its own strand only those from
    /// `strand_t` on (every other root there is skipped). Solved on that shorter stretch, the
    /// strand's neighbours, which lie about the ray's origin, are mostly rejected by their
    /// bounding spheres (`next_down`: a root at `strand_t` itself is not skipped).
    pub(super) fn line_roots(&self, i: usize, ray: &Ray, skip: &Skip, tmax: f64) -> [Option<FiberHit>; 2] {
        if i as u32 == skip.prim {
            return [None; 2];
        }
        // (A line from no fiber, `strand_t` = 0, reads no strand id: camera rays did not gain.)
        let tmin = if skip.strand_t > 0.0 && self.strands.seg_strand[i] == skip.strand { skip.strand_t.next_down() } else { 0.0 };
        self.strands.segments[i].intersect_both(ray, tmin, tmax)
    }

    /// Decides the roots `roots` of the line with segment `i` (its primitive id, found at `level`) as
    /// a one-traversal query does: the distance where the light stops there (an opaque root, or
    /// a trial that fails), or None. Walls passed are recorded as stops, partial crossings kept
    /// aside (one beyond [`LineStops::PARTIALS`] is decided at once, from the line's origin).
    pub(super) fn decide_roots(&self, line: &Line, roots: &[Option<FiberHit>; 2], i: usize, level: impl FnOnce() -> u8, stops: &mut LineStops) -> Option<f64> {
        let (mut level, seed) = (Some(level), stops.seed);
        for (which, h) in roots.iter().enumerate() {
            let Some(h) = h else { continue };
            match self.line_root(line, i, h, roots[1 - which].as_ref()) {
                Crossing::Skipped | Crossing::Inside => {}
                Crossing::Opaque => return Some(h.t),
                Crossing::Pass(p) => {
                    if p < 1.0 && root_trial(seed, h.t) >= p {
                        return Some(h.t);
                    }
                    stops.passed.record(h.t, p >= 1.0);
                }
                Crossing::Partial { a_d, radius, along } => {
                    let level = level.take().map_or(0, |l| l());
                    if !stops.keep(PartialRoot { t: h.t, prim: i as u32, level, a_d, radius, along }) && root_trial(seed, h.t) >= Crossing::partial_pass(a_d, radius, along, h.t, 0.0) {
                        return Some(h.t);
                    }
                }
            }
        }
        None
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
                    (n, _) if n > 1 => Crossing::Pass(self.strands.a_d(hit.prim)),
                    _ => Crossing::Opaque,
                }
            }
        }
    }
}

/// The walls a line query passed before its hit, for the counters. The traversal also meets
/// walls beyond its final hit, which do not count, so the nearest [`PassedWalls::KEPT`] are kept
/// with their distances; the count is exact unless more than that many lie before the hit.
#[derive(Clone, Copy, Debug)]
pub struct PassedWalls {
    t: [f64; PassedWalls::KEPT],
    free: [bool; PassedWalls::KEPT],
    kept: usize,
    /// Walls pushed out of the kept ones (the farthest), and the nearest of them.
    dropped: u64,
    dropped_free: u64,
    dropped_near: f64,
}

impl Default for PassedWalls {
    fn default() -> Self {
        Self { t: [0.0; Self::KEPT], free: [false; Self::KEPT], kept: 0, dropped: 0, dropped_free: 0, dropped_near: f64::INFINITY }
    }
}

impl PassedWalls {
    pub const KEPT: usize = 32;

    fn record(&mut self, t: f64, free: bool) {
        if self.kept < Self::KEPT {
            self.t[self.kept] = t;
            self.free[self.kept] = free;
            self.kept += 1;
            return;
        }
        let far = (0..Self::KEPT).max_by(|&a, &b| self.t[a].total_cmp(&self.t[b])).unwrap_or(0);
        let (t, free) = if t < self.t[far] { (std::mem::replace(&mut self.t[far], t), std::mem::replace(&mut self.free[far], free)) } else { (t, free) };
        self.dropped += 1;
        self.dropped_free += free as u64;
        self.dropped_near = self.dropped_near.min(t);
    }

    /// The farthest wall passed before `t` (0, the line's origin, if none).
    pub fn last_before(&self, t: f64) -> f64 {
        let kept = (0..self.kept).map(|k| self.t[k]).filter(|&x| x < t).fold(0.0, f64::max);
        if self.dropped_near < t { kept.max(self.dropped_near) } else { kept }
    }

    /// How many walls nearer than `t` were passed, and how many of them for certain (p = 1).
    pub fn before(&self, t: f64) -> (u64, u64) {
        let (mut all, mut free) = (0..self.kept).filter(|&k| self.t[k] < t).fold((0, 0), |(a, f), k| (a + 1, f + self.free[k] as u64));
        if self.dropped_near < t {
            all += self.dropped;
            free += self.dropped_free;
        }
        (all, free)
    }
}

/// What a line query has passed and kept aside: the walls it passed (its stops, for the
/// distances of partial crossings and for the counters) and its partial crossings, decided in
/// order after the traversal ([`LineStops::first_failing_partial`]).
#[derive(Clone, Copy, Debug)]
pub struct LineStops {
    /// The query's seed: every root's trial is [`root_trial`] of it.
    seed: u64,
    pub passed: PassedWalls,
    partial: [Option<PartialRoot>; LineStops::PARTIALS],
    partials: usize,
}

/// A partial crossing kept aside: where, on which primitive and level, and its shape.
#[derive(Clone, Copy, Debug)]
pub(super) struct PartialRoot {
    pub t: f64,
    pub prim: u32,
    pub level: u8,
    pub a_d: f64,
    pub radius: f64,
    pub along: f64,
}

impl LineStops {
    /// Partial crossings kept per query (a line starts inside a few strands at most); one
    /// beyond them is decided at once, from the line's origin.
    pub const PARTIALS: usize = 8;

    /// The state of one query whose trials draw on `seed`.
    pub fn new(seed: u64) -> Self {
        Self { seed, passed: PassedWalls::default(), partial: [None; Self::PARTIALS], partials: 0 }
    }

    /// Keeps a partial crossing aside; false when the buffer is full.
    pub(super) fn keep(&mut self, r: PartialRoot) -> bool {
        if self.partials == Self::PARTIALS {
            return false;
        }
        self.partial[self.partials] = Some(r);
        self.partials += 1;
        true
    }

    /// The nearest kept partial crossing before `limit` whose trial fails, deciding them in order
    /// of distance, each from the line's previous stop: the nearer of the walls passed and the
    /// partial crossings passed before it. Each accepted one becomes a stop.
    pub(super) fn first_failing_partial(&mut self, limit: f64) -> Option<PartialRoot> {
        let seed = self.seed;
        let kept = &mut self.partial[..self.partials];
        kept.sort_by(|a, b| a.map_or(f64::INFINITY, |r| r.t).total_cmp(&b.map_or(f64::INFINITY, |r| r.t)));
        let mut last_partial = 0.0f64;
        for r in kept.iter().flatten() {
            if !(r.t < limit) {
                break;
            }
            let last_stop = self.passed.last_before(r.t).max(last_partial);
            let p = Crossing::partial_pass(r.a_d, r.radius, r.along, r.t, last_stop);
            if root_trial(seed, r.t) >= p {
                return Some(*r);
            }
            self.passed.record(r.t, false);
            last_partial = r.t;
        }
        None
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
