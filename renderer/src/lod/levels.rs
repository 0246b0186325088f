//! The level-of-detail hierarchy of a built scene: each fur asset's levels (K ∈
//! [`LEVEL_GROUP_SIZES`]), which of them are built, and the per-ray level choice.
//!
//! Invariants: a ray only selects built levels (`built_for` maps any level to a built one); the
//! level never decreases along a path ([`ConeState::floor`]); the asset's box covers every level,
//! built or not, so the choice does not depend on pruning. The rules are in `docs/lod.md`.

use super::aggregate::{aggregate, median_width, morton_ranks};
use super::choice::{choose_level, selectable_levels};
use super::options::{LodError, LodOptions, LEVEL_GROUP_SIZES};
use crate::accel::Accel;
use crate::geometry::{ray_box, splat, v3, Ray, Segment};
use crate::strands::Strands;
use bcsdf::Vec3;
use std::time::Instant;

/// One level of a fur asset's LoD hierarchy ([`crate::lod`]).
#[derive(Debug)]
pub struct LodLevel {
    /// Strands per aggregate (1: the strands themselves).
    pub k: u32,
    /// Whether a ray can select it (else it has no segments and no BVH).
    pub built: bool,
    /// Median strand diameter (2 max(r0, r1)) of its segments.
    pub width: f64,
    /// Its global segment and strand ranges (empty when not built).
    pub first_segment: u32,
    pub segments: u32,
    pub first_strand: u32,
    pub strands: u32,
    /// Strands it would have (also when not built).
    pub aggregated_strands: u32,
    pub bvh: Option<Accel>,
    /// Seconds grouping + aggregating (0 for level 0) and building its BVH.
    pub aggregate_s: f64,
    pub bvh_build_s: f64,
}

impl LodLevel {
    /// Segments (32 B) + strand ids (4 B) + ρ (4 B) per segment, N (4 B) per strand, BVH.
    pub fn bytes(&self) -> usize {
        self.segments as usize * (std::mem::size_of::<Segment>() + 8) + self.strands as usize * 4 + self.bvh.as_ref().map_or(0, |b| b.bytes())
    }
}

/// One row of [`Hierarchy::report`].
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct LevelReport {
    pub asset: u32,
    pub level: u32,
    pub k: u32,
    pub built: bool,
    /// Median strand diameter of the level (scene units).
    pub width: f64,
    /// Strands of the level (also when not built); segments stored (0 when not built).
    pub strands: u32,
    pub segments: u32,
    pub aggregate_s: f64,
    pub bvh_build_s: f64,
    /// Segments, strand ids, ρ, N and BVH of the level (its share of the scene's BVH is not
    /// counted when it is the asset's only built level).
    pub bytes: u64,
    /// Whether its segments are in the scene's BVH (the asset's only built level).
    pub in_scene_bvh: bool,
}

/// The levels of one fur asset.
#[derive(Debug)]
pub struct AssetLevels {
    pub levels: Vec<LodLevel>,
    /// `levels[l].width`, for the level choice.
    pub widths: Vec<f64>,
    /// Morton rank of each level-0 strand (asset-local index).
    pub rank: Vec<u32>,
    /// Bounds of all its levels (built or not).
    pub lo: Vec3,
    pub hi: Vec3,
    /// The only built level, when just one is: its segments then live in the scene's BVH (one
    /// traversal per ray instead of one per asset; nothing to choose).
    pub single_level: Option<u8>,
    /// The built level that stands in for each level: itself when built, else the next coarser
    /// built one (else the coarsest built). Rays only choose built levels (pruning), but a ray
    /// that does not start from the camera's path (e.g. `bench-bvh`'s secondary rays) or a
    /// footprint rounded just below its bound must still see the fur.
    pub built_for: Vec<u8>,
}

/// The part of a path's state the `lod` level choice reads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ConeState {
    /// Distance travelled from the camera to the current ray's origin.
    pub path_len: f64,
    /// Lowest level the ray may use (never decreases along a path).
    pub floor: u8,
}

/// The scene's LoD state (`--method lod`; empty for the other methods): every asset's levels,
/// the pixel spread angle α, the cap D of the path length in the footprint, the footprint
/// fraction f and the bounce rule's floor level.
#[derive(Debug, Default)]
pub struct Hierarchy {
    pub assets: Vec<AssetLevels>,
    pub spread: f64,
    pub max_distance: f64,
    pub fraction: f64,
    pub bounce_floor: Option<u8>,
}

impl Hierarchy {
    /// The level a ray with cone state `cone` uses for `asset` when it enters the asset's
    /// bounds at distance `t`.
    #[inline]
    pub fn level_for(&self, asset: &AssetLevels, cone: ConeState, t: f64) -> usize {
        let footprint = self.spread * (cone.path_len + t.max(0.0)).min(self.max_distance);
        let l = choose_level(&asset.widths, self.fraction, footprint, cone.floor as usize);
        asset.built_for[l] as usize
    }

    /// The level of `asset` a ray with cone state `cone` traverses and that level's BVH, when
    /// the ray enters the asset's box before `tmax` and the level has a BVH.
    #[inline]
    pub fn level_bvh<'a>(&self, asset: &'a AssetLevels, ray: &Ray, cone: ConeState, tmax: f64) -> Option<(usize, &'a Accel)> {
        let (t0, _) = ray_box(ray, asset.lo, asset.hi)?;
        if t0 >= tmax {
            return None;
        }
        let l = self.level_for(asset, cone, t0);
        asset.levels[l].bvh.as_ref().map(|b| (l, b))
    }

    /// The assets whose levels have BVHs of their own (more than one built level).
    pub fn multi_level(&self) -> impl Iterator<Item = &AssetLevels> {
        self.assets.iter().filter(|a| a.single_level.is_none())
    }

    /// Per asset and level: what was built and what it cost (the `lod` statistics).
    pub fn report(&self) -> Vec<LevelReport> {
        let mut out = Vec::new();
        for (ai, a) in self.assets.iter().enumerate() {
            for (l, lev) in a.levels.iter().enumerate() {
                out.push(LevelReport {
                    asset: ai as u32,
                    level: l as u32,
                    k: lev.k,
                    built: lev.built,
                    width: lev.width,
                    strands: lev.aggregated_strands,
                    segments: lev.segments,
                    aggregate_s: lev.aggregate_s,
                    bvh_build_s: lev.bvh_build_s,
                    bytes: lev.bytes() as u64,
                    in_scene_bvh: a.single_level == Some(l as u8),
                });
            }
        }
        out
    }

    /// Heap bytes of the level BVHs.
    pub fn bvh_bytes(&self) -> usize {
        self.assets.iter().flat_map(|a| &a.levels).filter_map(|l| l.bvh.as_ref()).map(|b| b.bytes()).sum()
    }
}

/// Appends one fur asset's LoD levels ([`crate::lod`]): level 0 is the strands as grown, the
/// others their aggregates; levels no ray can select get no segments. `reach` = (camera
/// position, spread angle α, footprint cap distance D): a ray meets the asset's box after a
/// path of at least the camera's distance d to the box (a path is never shorter than the
/// straight line), so its footprints lie in [α·min(d, D), α·D]. Level BVHs are built by the
/// caller. `clumps`: each strand's clump when the asset is clumped (the grouping follows them).
#[allow(clippy::too_many_arguments)]
pub fn add_asset_levels(
    out: &mut Strands,
    asset: Vec<Segment>,
    count: usize,
    clumps: Option<&[u32]>,
    first_strand: u32,
    index: usize,
    lod: &LodOptions,
    reach: (Vec3, f64, f64),
    bounce_floor: Option<usize>,
) -> Result<AssetLevels, LodError> {
    let mut levels = Vec::new();
    let mut parts: Vec<(Vec<Segment>, Vec<f32>, Vec<u32>)> = Vec::new();
    let per = asset.len().checked_div(count).unwrap_or(0);
    let roots: Vec<Vec3> = (0..count).map(|s| v3(asset[s * per].p0)).collect();
    let rank = morton_ranks(&roots);
    // Coarse levels first (they read the strands), then level 0 takes the strands themselves
    // (no copy of the largest level).
    let mut coarse = Vec::new();
    for &k in &LEVEL_GROUP_SIZES[1..] {
        let t = Instant::now();
        let a = aggregate(index, &asset, count, k as usize, clumps)?;
        coarse.push((k, t.elapsed().as_secs_f64(), (a.segments, a.seg_rho, a.strand_n)));
    }
    let level0 = (vec![1.0; asset.len()], vec![1; count]);
    let all = std::iter::once((1, 0.0, (asset, level0.0, level0.1))).chain(coarse);
    for (k, aggregate_s, (segs, rho, n)) in all {
        levels.push(LodLevel {
            k,
            built: false,
            width: median_width(&segs, &n),
            first_segment: 0,
            segments: 0,
            first_strand: 0,
            strands: 0,
            aggregated_strands: n.len() as u32,
            bvh: None,
            aggregate_s,
            bvh_build_s: 0.0,
        });
        parts.push((segs, rho, n));
    }
    let widths: Vec<f64> = levels.iter().map(|l| l.width).collect();
    // The asset's box over every level, built or not (the level choice reads where a ray enters
    // it, which must not depend on pruning), padded like the BVH boxes (f32 bounds of f64
    // geometry).
    let (mut lo, mut hi) = (splat(f64::INFINITY), splat(f64::NEG_INFINITY));
    for g in parts.iter().flat_map(|p| &p.0) {
        let (a, b) = g.bounds();
        lo = lo.min(v3(a));
        hi = hi.max(v3(b));
    }
    let pad = |v: Vec3| splat(1e-6 * (1.0 + v.abs().max_component()));
    let (lo, hi) = (lo - pad(lo), hi + pad(hi));
    let (eye, spread, cap) = reach;
    let nearest = eye.max(lo).min(hi);
    let footprints = (spread * (nearest - eye).length().min(cap), spread * cap);
    let selectable = selectable_levels(&widths, lod.fraction, footprints, bounce_floor);
    let mut next_strand = first_strand;
    for ((lev, (segs, rho, n)), sel) in levels.iter_mut().zip(parts).zip(selectable) {
        if !(sel || lod.build_all_levels) || n.is_empty() {
            continue;
        }
        lev.built = true;
        lev.first_segment = out.segments.len() as u32;
        lev.segments = segs.len() as u32;
        lev.first_strand = next_strand;
        lev.strands = n.len() as u32;
        out.append_aggregated(segs, rho, n, next_strand);
        next_strand += lev.strands;
    }
    let built: Vec<usize> = levels.iter().enumerate().filter(|(_, l)| l.built).map(|(i, _)| i).collect();
    let single_level = (built.len() == 1).then(|| built[0] as u8);
    let coarsest_built = built.last().copied().unwrap_or(0);
    let built_for = (0..levels.len()).map(|l| built.iter().copied().find(|&b| b >= l).unwrap_or(coarsest_built) as u8).collect();
    Ok(AssetLevels { levels, widths, rank, lo, hi, single_level, built_for })
}
