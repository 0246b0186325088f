//! The scene's fur strands as stored for rendering: segments, each segment's strand and, for
//! aggregated strands, each segment's density ρ and each strand's fiber count N.
//!
//! Invariant: `seg_strand` has one entry per segment; `seg_rho` is either empty (nothing is
//! aggregated: every fiber is single) or has one entry per segment, and then `strand_n` has one
//! entry per strand. After the BVH build the segments of each BVH are stored in its leaf order.

use crate::accel::{Accel, BuildRef};
use crate::geometry::Segment;

#[derive(Debug, Default)]
pub struct Strands {
    pub segments: Vec<Segment>,
    pub seg_strand: Vec<u32>,
    pub seg_rho: Vec<f32>,
    pub strand_n: Vec<u32>,
}

impl Strands {
    /// Appends `strands` strands of equal segment count, stored one after the other, numbering
    /// them from `first_strand`.
    pub fn append(&mut self, segs: Vec<Segment>, strands: usize, first_strand: u32) {
        let per = segs.len() / strands.max(1);
        self.seg_strand.extend((0..segs.len()).map(|j| first_strand + (j / per.max(1)) as u32));
        self.segments.extend(segs);
    }

    /// [`Self::append`] for aggregated strands: with their per-segment ρ and per-strand N.
    pub fn append_aggregated(&mut self, segs: Vec<Segment>, rho: Vec<f32>, n: Vec<u32>, first_strand: u32) {
        self.append(segs, n.len(), first_strand);
        self.seg_rho.extend(rho);
        self.strand_n.extend(n);
    }

    /// Fibers N of a strand and the density ρ of a segment (1, 1 for single fibers).
    #[inline]
    pub fn aggregate_of(&self, strand: u32, prim: u32) -> (u32, f64) {
        match (self.strand_n.get(strand as usize), self.seg_rho.get(prim as usize)) {
            (Some(&n), Some(&r)) => (n, r as f64),
            _ => (1, 1.0),
        }
    }

    /// Heap bytes of the four arrays.
    pub fn bytes(&self) -> usize {
        self.segments.len() * std::mem::size_of::<Segment>() + self.seg_strand.len() * 4 + self.seg_rho.len() * 4 + self.strand_n.len() * 4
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

    /// Stores `segments[range]` (and their strand ids and ρ) in the leaf order of `bvh` and
    /// renumbers its ids, so a traversal reads neighbouring segments from neighbouring memory
    /// instead of chasing ids across the whole array.
    pub fn reorder_in_leaf_order(&mut self, bvh: &mut Accel, range: std::ops::Range<usize>) {
        let mut new_seg = Vec::with_capacity(range.len());
        let mut new_strand = Vec::with_capacity(range.len());
        let mut new_rho = Vec::with_capacity(range.len());
        let has_rho = !self.seg_rho.is_empty();
        for p in bvh.prims_mut().iter_mut() {
            let i = *p as usize;
            if range.contains(&i) {
                new_seg.push(self.segments[i]);
                new_strand.push(self.seg_strand[i]);
                if has_rho {
                    new_rho.push(self.seg_rho[i]);
                }
                *p = (range.start + new_seg.len() - 1) as u32;
            }
        }
        debug_assert_eq!(new_seg.len(), range.len());
        self.segments[range.clone()].copy_from_slice(&new_seg);
        self.seg_strand[range.clone()].copy_from_slice(&new_strand);
        if has_rho {
            self.seg_rho[range].copy_from_slice(&new_rho);
        }
    }
}
