//! The scene's fur strands as stored for rendering: segments, each segment's strand and, for
//! aggregated strands, each segment's density ρ and direct transmission A_d and each strand's
//! fiber count N.
//!
//! Invariant: `seg_strand` has one entry per segment; `seg_rho` and `seg_a_d` are either empty
//! (nothing is aggregated: every fiber is single) or have one entry per segment, and then
//! `strand_n` has one entry per strand. `seg_prev` and `seg_next` link each segment to its
//! neighbours along its strand ([`NO_LINK`] at the ends). After the BVH build the segments of
//! each BVH are stored in its leaf order, and the links follow.

use crate::accel::{Accel, BuildRef};
use crate::geometry::Segment;

#[derive(Debug, Default)]
pub struct Strands {
    pub segments: Vec<Segment>,
    pub seg_strand: Vec<u32>,
    pub seg_rho: Vec<f32>,
    /// A_d(N, ρ) of each segment, computed once: every wall a line meets and every aggregated
    /// hit needs it, and the fit costs a `powf`.
    pub seg_a_d: Vec<f64>,
    pub strand_n: Vec<u32>,
    pub seg_prev: Vec<u32>,
    pub seg_next: Vec<u32>,
}

/// No neighbour: the segment ends its strand.
pub const NO_LINK: u32 = u32::MAX;

/// How far along its strand [`Strands::inside_near`] looks from a segment, each way.
const NEAR_LINKS: usize = 32;

impl Strands {
    /// Appends `strands` strands of equal segment count, stored one after the other, numbering
    /// them from `first_strand`.
    pub fn append(&mut self, segs: Vec<Segment>, strands: usize, first_strand: u32) {
        let per = segs.len() / strands.max(1);
        let base = self.segments.len() as u32;
        self.seg_strand.extend((0..segs.len()).map(|j| first_strand + (j / per.max(1)) as u32));
        let local = |j: usize| j % per.max(1);
        self.seg_prev.extend((0..segs.len()).map(|j| if local(j) > 0 { base + j as u32 - 1 } else { NO_LINK }));
        self.seg_next.extend((0..segs.len()).map(|j| if local(j) + 1 < per && j + 1 < segs.len() { base + j as u32 + 1 } else { NO_LINK }));
        self.segments.extend(segs);
    }

    /// [`Self::append`] for aggregated strands: with their per-segment ρ and per-strand N.
    pub fn append_aggregated(&mut self, segs: Vec<Segment>, rho: Vec<f32>, n: Vec<u32>, first_strand: u32) {
        let first_seg = self.segments.len();
        self.append(segs, n.len(), first_strand);
        self.seg_rho.extend(rho);
        self.strand_n.extend(n);
        // From each new segment's own (N, ρ), as `aggregate_of` reads them.
        for i in first_seg..self.segments.len() {
            let a_d = match self.aggregate_of(self.seg_strand[i], i as u32) {
                (n, rho) if n > 1 => bcsdf::aggregated::direct_transmission(n as f64, rho),
                _ => 0.0,
            };
            self.seg_a_d.push(a_d);
        }
    }

    /// Fibers N of a strand and the density ρ of a segment (1, 1 for single fibers).
    #[inline]
    pub fn aggregate_of(&self, strand: u32, prim: u32) -> (u32, f64) {
        match (self.strand_n.get(strand as usize), self.seg_rho.get(prim as usize)) {
            (Some(&n), Some(&r)) => (n, r as f64),
            _ => (1, 1.0),
        }
    }

    /// The direct transmission A_d of segment `prim` of an aggregated strand (0 for single
    /// fibers).
    #[inline]
    pub fn a_d(&self, prim: u32) -> f64 {
        self.seg_a_d.get(prim as usize).copied().unwrap_or(0.0)
    }

    /// Whether `p` lies inside the solid of a segment of the strand of segment `seg` near it: `seg`
    /// itself unless `skip_self`, and its neighbours each way while their bounding spheres hold `p`
    /// (at most [`NEAR_LINKS`]; a smooth strand does not come back within reach after it has left
    /// it). Used to tell the strand's own walls from the walls of its segments inside it.
    pub fn inside_near(&self, seg: usize, p: bcsdf::Vec3, skip_self: bool) -> bool {
        if !skip_self && self.segments[seg].contains(p) {
            return true;
        }
        for links in [&self.seg_prev, &self.seg_next] {
            let mut j = links[seg];
            for _ in 0..NEAR_LINKS {
                if j == NO_LINK {
                    break;
                }
                let g = &self.segments[j as usize];
                let (p0, p1) = (crate::geometry::v3(g.p0), crate::geometry::v3(g.p1));
                let reach = 0.5 * (p1 - p0).length() + g.max_radius();
                if (p - (p0 + p1) * 0.5).length_squared() > reach * reach {
                    // Out of this neighbour's reach: the ones beyond it are farther along.
                    break;
                }
                if g.contains(p) {
                    return true;
                }
                j = links[j as usize];
            }
        }
        false
    }

    /// Heap bytes of the six arrays.
    pub fn bytes(&self) -> usize {
        self.segments.len() * std::mem::size_of::<Segment>() + (self.seg_strand.len() + self.seg_prev.len() + self.seg_next.len()) * 4 + self.seg_rho.len() * 4 + self.seg_a_d.len() * 8 + self.strand_n.len() * 4
    }

    /// BVH build references of `segments[range]` (ids = indices).
    pub fn refs(&self, range: std::ops::Range<usize>) -> Vec<BuildRef> {
        use rayon::prelude::*;
        self.segments[range.clone()]
            .par_iter()
            .zip(range.into_par_iter())
            .map(|(s, i)| {
                let (min, max) = s.bounds();
                BuildRef { min, max, id: i as u32 }
            })
            .collect()
    }

    /// Stores `segments[range]` (and their strand ids, ρ and A_d) in the leaf order of `bvh` and
    /// renumbers its ids, so a traversal reads neighbouring segments from neighbouring memory
    /// instead of chasing ids across the whole array.
    pub fn reorder_in_leaf_order(&mut self, bvh: &mut Accel, range: std::ops::Range<usize>) {
        let mut new_seg = Vec::with_capacity(range.len());
        let mut new_strand = Vec::with_capacity(range.len());
        let mut new_rho = Vec::with_capacity(range.len());
        let mut new_a_d = Vec::with_capacity(range.len());
        let has_rho = !self.seg_rho.is_empty();
        let mut order = Vec::with_capacity(range.len());
        for p in bvh.prims_mut().iter_mut() {
            let i = *p as usize;
            if range.contains(&i) {
                order.push(i);
                new_seg.push(self.segments[i]);
                new_strand.push(self.seg_strand[i]);
                if has_rho {
                    new_rho.push(self.seg_rho[i]);
                    new_a_d.push(self.seg_a_d[i]);
                }
                *p = (range.start + new_seg.len() - 1) as u32;
            }
        }
        debug_assert_eq!(new_seg.len(), range.len());
        // The links follow (a strand's segments all lie in one range).
        let mut new_of = vec![NO_LINK; range.len()];
        for (k, &i) in order.iter().enumerate() {
            new_of[i - range.start] = (range.start + k) as u32;
        }
        let relink = |l: u32| if l != NO_LINK && range.contains(&(l as usize)) { new_of[l as usize - range.start] } else { l };
        let new_prev: Vec<u32> = order.iter().map(|&i| relink(self.seg_prev[i])).collect();
        let new_next: Vec<u32> = order.iter().map(|&i| relink(self.seg_next[i])).collect();
        self.seg_prev[range.clone()].copy_from_slice(&new_prev);
        self.seg_next[range.clone()].copy_from_slice(&new_next);
        self.segments[range.clone()].copy_from_slice(&new_seg);
        self.seg_strand[range.clone()].copy_from_slice(&new_strand);
        if has_rho {
            self.seg_rho[range.clone()].copy_from_slice(&new_rho);
            self.seg_a_d[range].copy_from_slice(&new_a_d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::aggregated::direct_transmission;
    use bcsdf::Vec3;

    #[test]
    fn direct_transmission_is_stored_per_segment_of_aggregated_strands() {
        let seg = |x: f64| Segment::new(Vec3::new(x, 0.0, 0.0), 0.1, Vec3::new(x, 0.0, 1.0), 0.1);
        let mut s = Strands::default();
        assert_eq!(s.a_d(0), 0.0, "no aggregates: single fibers");
        // Two strands of two segments: N = 8 and N = 1 (a single fiber among aggregates).
        s.append_aggregated(vec![seg(0.0), seg(0.0), seg(1.0), seg(1.0)], vec![0.1, 0.3, 0.2, 0.2], vec![8, 1], 0);
        assert_eq!(s.seg_a_d.len(), s.segments.len());
        for (prim, rho) in [(0u32, 0.1f32), (1, 0.3)] {
            assert_eq!(s.a_d(prim), direct_transmission(8.0, rho as f64));
            assert!(s.a_d(prim) > 0.0 && s.a_d(prim) < 1.0);
        }
        assert_eq!((s.a_d(2), s.a_d(3)), (0.0, 0.0), "N = 1 transmits nothing directly");
    }
}
