//! Aggregated strand geometry (MODEL.md §3, §5): neighbouring strands of a fur asset are grouped
//! into aggregates of about K strands, each drawn as one thick strand along the group's mean
//! centreline.
//!
//! **Grouping rule.** The roots (first vertex of each strand) are sorted along a Morton
//! (Z-order) curve over the asset's root bounding box (21 bits per axis; ties by strand index),
//! and the sorted list is cut into consecutive runs of K strands (the last run holds the rest).
//! Every strand lands in exactly one group, N = group size, and neighbours on the curve are
//! neighbours on the surface, so groups are compact patches of roots (a run that straddles a
//! jump of the curve is less compact: its covering radius grows, see the ρ clamp below).
//!
//! **Aggregated strand.** Strands of one asset share their segment count, so vertex k of the
//! aggregate is the mean of the members' vertices k. Its covering radius at vertex k is
//! R_k = max_j (|v_k^j − v̄_k| + r_k^j) (every member inside the thick cone), then clamped to
//! [r̄_k √(N/0.6), r̄_k √(N/0.05)] (r̄_k the members' mean radius) so that the density
//! ρ = N r̄² / R² stays inside the network's domain [0.05, 0.6]: a tight group is widened to
//! ρ = 0.6, a sprawling one is shrunk to ρ = 0.05 and then covers its members only partly.
//! Each segment stores ρ = N (r̄_0² + r̄_1²) / (R_0² + R_1²) (clamped to the domain). A group of
//! one strand is that strand unchanged (N = 1, ρ = 1: rendered with the single fiber).
//!
//! **Levels (`--method lod`).** Each fur asset gets the levels K ∈ {1, 8, 64, 512}
//! ([`LEVEL_GROUP_SIZES`]; level 0 = every strand), all cut from the *same* Morton order, so
//! the groups nest: the level-l' aggregate that contains strand rank r is r / K_l'
//! ([`ancestor_rank`]). Each built level has its own BVH, except that an asset with a single
//! built level puts it in the scene's BVH (one traversal per ray, nothing to choose). A level's
//! width is the median over its segments of 2 × max(r0, r1) (its typical strand diameter).
//!
//! **Level choice.** A ray carries a cone: spread angle α = 2 tan(fov/2) / height (one pixel at
//! unit distance) and the path length travelled so far, so its footprint at distance t along
//! the current ray is w = α · min(path length + t, D), where D is the distance from the camera to
//! the farthest corner of the fur's bounds (a secondary path is not given a wider cone than a
//! camera ray gets at the farthest fur; it also bounds which levels can ever be chosen). For each
//! fur asset the ray meets, w is taken where the ray enters the asset's bounding box (the
//! smallest footprint along the ray inside it, i.e. the conservative, finer choice), and the
//! level is the coarsest l with width_l ≤ f · w (f = `--lod-fraction`, default 1.0), else 0.
//! Rule `bounce` also raises every ray that leaves a scattering vertex (extension and shadow
//! rays) to at least the level of K = 64 (`--lod-bounce-k`).
//!
//! **Paths across levels.** The level index never decreases along a path: every ray uses at
//! least the level of the path's previous fur hit (a path that went coarse stays coarse, so it
//! never sees the fine strands inside an aggregate it already scattered from). A ray leaving a
//! strand of level l that is traced at a coarser level l' starts inside the level-l' aggregate
//! containing that strand (and often inside overlapping neighbours): it leaves them through
//! partial crossings (next paragraph). An earlier rule skipped the containing aggregate outright
//! and counted the neighbours as full crossings; the partial crossings lowered `lod-bounce`'s
//! error floor on `furball` from 0.019 to 0.008 (measured with `--spp 8,32`).
//!
//! **Rays that start inside an aggregate.** Aggregates overlap (their covering radii are
//! larger than their share of the fur's volume), and a `lod` ray leaving a fine strand starts
//! inside the coarser aggregates around it, so rays meet aggregates from inside: the hit is where
//! they leave. Such a ray crosses only part of the bundle: with ℓ its distance from the origin to
//! the exit and ℓ̄ = (π/2) R / max(cos θ, 0.1) the mean chord of a full crossing (π R / 2 across a
//! circle of radius R, lengthened by the inclination θ between ray and cross-section), it makes
//! the fraction c = min(ℓ/ℓ̄, 1) of a crossing and passes straight through with probability A_d^c
//! (Beer–Lambert in the homogenised bundle: a full crossing c = 1 gives A_d, a ray starting at
//! the wall c → 0 passes). Otherwise it scatters there with the aggregated BCSDF weighted
//! 1/(1 − A_d), as at an entry: the scattered energy is taken proportional to the interaction
//! probability, (1 − A_d^c)/(1 − A_d) of a full crossing's; in a lossless furnace the expected
//! throughput stays 1. Shadow rays multiply A_d^c. Before this rule an exit counted as a full
//! crossing, a semi-opaque shell around every fine strand: on the `block` scene `lod-bounce` had
//! an error floor of 0.164 (now 0.043) against `aggregated`'s 0.025.
//!
//! **Pruning.** A path reaches an asset only after travelling at least the camera's distance d
//! to the asset's box (a path is never shorter than the straight line), so its footprints
//! there lie in [α·min(d, D), α·D]. The choice is piecewise constant in w and changes only
//! where f·w crosses a level width, so evaluating it at those widths inside the interval and at
//! both ends (with and without the bounce floor) lists every level a ray can select
//! ([`selectable_levels`]); the others are aggregated (to learn their width) but get no
//! segments and no BVH. With thin fur far from the camera this drops level 0 itself.

use crate::geometry::{v3, Segment};
use bcsdf::aggregated::RHO_DOMAIN;
use bcsdf::Vec3;

/// How fur is rendered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Every strand, single-fiber BCSDF.
    #[default]
    Reference,
    /// Aggregated geometry, single-fiber BCSDF on the thick strands (the industry's shortcut).
    Naive,
    /// Aggregated geometry, aggregated BCSDF with the network's outputs at every hit.
    Aggregated,
    /// The level-of-detail hierarchy (K ∈ [`LEVEL_GROUP_SIZES`]), a level chosen per ray by
    /// [`LodRule`]; aggregated BCSDF on aggregated levels.
    Lod,
}

/// How `lod` chooses a level for a ray (see the module documentation, "Level choice").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LodRule {
    /// The coarsest level whose strand width is under `fraction` × the ray-cone footprint (the
    /// default: on `furball` it has no measurable bias, `bounce` has relMSE ≈ 0.04 at equal
    /// speed; README, "bench").
    #[default]
    Footprint,
    /// `footprint`, and every ray leaving a scattering vertex uses at least the level of
    /// K = `bounce_k` (default [`BOUNCE_LEVEL_K`]).
    Bounce,
}

/// How the network is evaluated at aggregated hits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum InferenceMode {
    /// One network call (three colour lanes) per hit.
    #[default]
    Inline,
    /// Tables over (ρ, θ_i) per (material, N), built once per scene, interpolated bilinearly
    /// ([`crate::cache`]).
    Cached,
}

/// Strands per aggregate of the LoD levels: level 0 is every strand.
pub const LEVEL_GROUP_SIZES: [u32; 4] = [1, 8, 64, 512];
/// The `bounce` rule's default floor after the first scattering event: the level of this K.
pub const BOUNCE_LEVEL_K: u32 = 64;
/// Default footprint fraction f: a level is fine enough while its width ≤ f × footprint.
pub const DEFAULT_FRACTION: f64 = 1.0;

/// Level-of-detail options for building a scene.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LodOptions {
    pub method: Method,
    /// Strands per aggregate (K) for `naive`/`aggregated`; ignored by `reference` and `lod`.
    pub group_size: u32,
    /// `lod`: the level-choice rule and its footprint fraction f.
    pub rule: LodRule,
    pub fraction: f64,
    /// `lod`: image height the footprints are computed for (pixel spread angle =
    /// 2 tan(fov/2) / height).
    pub image_height: u32,
    /// `lod`: also build levels no ray can select (for measuring what pruning saves).
    pub build_all_levels: bool,
    /// `lod`, rule `bounce`: K of the floor level after the first scattering event.
    pub bounce_k: u32,
    pub inference: InferenceMode,
}

impl Default for LodOptions {
    fn default() -> Self {
        LodOptions {
            method: Method::Reference,
            group_size: 8,
            rule: LodRule::default(),
            fraction: DEFAULT_FRACTION,
            image_height: 256,
            build_all_levels: false,
            bounce_k: BOUNCE_LEVEL_K,
            inference: InferenceMode::Inline,
        }
    }
}

/// Largest K: the network's N domain ends at 1000.
pub const MAX_GROUP_SIZE: u32 = 1000;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LodError {
    #[error("--group-size must be in [1, {MAX_GROUP_SIZE}] (the network's N domain), got {0}")]
    GroupSize(u32),
    #[error("--lod-fraction must be a finite number > 0, got {0}")]
    Fraction(f64),
    #[error("--height must be at least 1")]
    Height,
    #[error("--lod-bounce-k must be one of the aggregated levels 8, 64, 512, got {0}")]
    BounceK(u32),
    #[error("fur asset {asset}: {segments} segments are not {strands} strands of equal segment count")]
    Ragged { asset: usize, segments: usize, strands: usize },
}

impl LodOptions {
    pub fn validate(&self) -> Result<(), LodError> {
        if self.group_size == 0 || self.group_size > MAX_GROUP_SIZE {
            return Err(LodError::GroupSize(self.group_size));
        }
        if !(self.fraction > 0.0 && self.fraction.is_finite()) {
            return Err(LodError::Fraction(self.fraction));
        }
        if self.image_height == 0 {
            return Err(LodError::Height);
        }
        if !LEVEL_GROUP_SIZES[1..].contains(&self.bounce_k) {
            return Err(LodError::BounceK(self.bounce_k));
        }
        Ok(())
    }
}

/// The aggregated version of one fur asset.
#[derive(Clone, Debug, Default)]
pub struct Aggregated {
    /// Segments of the aggregated strands, strand after strand (`per` each).
    pub segments: Vec<Segment>,
    /// Density ρ per segment.
    pub seg_rho: Vec<f32>,
    /// N per aggregated strand.
    pub strand_n: Vec<u32>,
    /// Member strands (asset-local indices) per aggregated strand.
    pub groups: Vec<Vec<u32>>,
}

fn spread(x: u64) -> u64 {
    // Interleave: 21 bits → every third bit.
    let mut x = x & 0x1f_ffff;
    x = (x | (x << 32)) & 0x1f00000000ffff;
    x = (x | (x << 16)) & 0x1f0000ff0000ff;
    x = (x | (x << 8)) & 0x100f00f00f00f00f;
    x = (x | (x << 4)) & 0x10c30c30c30c30c3;
    x = (x | (x << 2)) & 0x1249249249249249;
    x
}

/// Groups points into runs of `k` along a Morton curve over their bounding box (see the module
/// documentation). Every index appears exactly once; deterministic.
pub fn group_by_root(roots: &[Vec3], k: usize) -> Vec<Vec<u32>> {
    let k = k.max(1);
    let mut lo = Vec3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = -lo;
    for r in roots {
        lo = lo.min(*r);
        hi = hi.max(*r);
    }
    let ext = hi - lo;
    let size = ext.x.max(ext.y).max(ext.z);
    let scale = if size > 0.0 && size.is_finite() { ((1u64 << 21) - 1) as f64 / size } else { 0.0 };
    let q = |v: f64| -> u64 { if v.is_finite() { (v * scale).clamp(0.0, ((1u64 << 21) - 1) as f64) as u64 } else { 0 } };
    let mut keyed: Vec<(u64, u32)> = roots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let d = *r - lo;
            (spread(q(d.x)) | (spread(q(d.y)) << 1) | (spread(q(d.z)) << 2), i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.chunks(k).map(|c| c.iter().map(|&(_, i)| i).collect()).collect()
}

/// The Morton rank of every point (its position in [`group_by_root`]'s order): the groups of
/// any K are the consecutive runs of K ranks.
pub fn morton_ranks(roots: &[Vec3]) -> Vec<u32> {
    let order = group_by_root(roots, 1);
    let mut rank = vec![0u32; roots.len()];
    for (r, g) in order.iter().enumerate() {
        rank[g[0] as usize] = r as u32;
    }
    rank
}

/// Index of the aggregate of size `k` that holds the strand of Morton rank `rank`.
#[inline]
pub fn ancestor_rank(rank: u32, k: u32) -> u32 {
    rank / k.max(1)
}

/// The coarsest level whose width is at most `fraction` × `footprint` (0 if none), at least
/// `floor`. `widths` are per level, level 0 first.
#[inline]
pub fn choose_level(widths: &[f64], fraction: f64, footprint: f64, floor: usize) -> usize {
    let limit = fraction * footprint;
    let mut best = 0;
    for (l, &w) in widths.iter().enumerate() {
        if w <= limit {
            best = l;
        }
    }
    best.max(floor).min(widths.len().saturating_sub(1))
}

/// Which levels [`choose_level`] can return for footprints in `[min, max]` = `footprints` and
/// the path floors a path can reach (`bounce_floor`: the bounce rule's floor, if any). See the
/// module documentation, "Pruning".
pub fn selectable_levels(widths: &[f64], fraction: f64, footprints: (f64, f64), bounce_floor: Option<usize>) -> Vec<bool> {
    let mut sel = vec![false; widths.len()];
    if widths.is_empty() {
        return sel;
    }
    let (min, max) = footprints;
    let mut footprints = vec![min, max];
    footprints.extend(widths.iter().map(|w| w / fraction).filter(|w| (min..=max).contains(w)));
    let mut chosen: Vec<usize> = footprints.iter().map(|&w| choose_level(widths, fraction, w, 0)).collect();
    if let Some(b) = bounce_floor {
        chosen.extend(chosen.clone().into_iter().map(|l| l.max(b).min(widths.len() - 1)));
    }
    // A path floor is a level chosen earlier on the path: the max of two selectable levels is
    // one of them, so the set is closed already.
    for l in chosen {
        sel[l] = true;
    }
    sel
}

/// Median of `2 × max(r0, r1)` over `segments` (0 for none).
/// The fraction of a full crossing made by a ray that started inside an aggregated strand of
/// radius `radius` and leaves it after `t`, with `along` = cos of the angle between the ray and
/// the strand's axis (see the module documentation).
pub fn exit_crossing(t: f64, radius: f64, along: f64) -> f64 {
    // NaN `along` (a degenerate tangent) takes the longest chord, as along the axis (f64::max
    // ignores NaN).
    let across = (1.0 - along * along).max(0.0).sqrt().max(0.1);
    let chord = 0.5 * std::f64::consts::PI * radius / across;
    if chord > 0.0 && chord.is_finite() && t.is_finite() {
        (t.max(0.0) / chord).min(1.0)
    } else {
        1.0
    }
}

/// The probability of passing straight through a crossing that makes the fraction `crossing`
/// of a full one, A_d^c (A_d itself for a full crossing); used by paths and shadow rays alike.
pub fn crossing_transmission(a_d: f64, crossing: f64) -> f64 {
    if crossing < 1.0 { a_d.powf(crossing) } else { a_d }
}

pub fn median_width(segments: &[Segment]) -> f64 {
    let mut d: Vec<f32> = segments.iter().map(|s| 2.0 * s.r0.max(s.r1)).collect();
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, f32::total_cmp);
    *m as f64
}

/// Aggregates `strands` strands of `per` segments each (stored strand after strand in
/// `segments`) into groups of about `k` (see the module documentation).
pub fn aggregate(asset: usize, segments: &[Segment], strands: usize, k: usize) -> Result<Aggregated, LodError> {
    if strands == 0 {
        return Ok(Aggregated::default());
    }
    if !segments.len().is_multiple_of(strands) || segments.is_empty() {
        return Err(LodError::Ragged { asset, segments: segments.len(), strands });
    }
    let per = segments.len() / strands;
    let roots: Vec<Vec3> = (0..strands).map(|s| v3(segments[s * per].p0)).collect();
    let groups = group_by_root(&roots, k);
    // Vertex k of strand s and its radius.
    let vert = |s: usize, k: usize| -> (Vec3, f64) {
        if k == 0 {
            let g = &segments[s * per];
            (v3(g.p0), g.r0 as f64)
        } else {
            let g = &segments[s * per + k - 1];
            (v3(g.p1), g.r1 as f64)
        }
    };
    let built: Vec<(Vec<Segment>, Vec<f32>, u32)> = {
        use rayon::prelude::*;
        groups
            .par_iter()
            .map(|g| {
                let n = g.len();
                if n == 1 {
                    let s = g[0] as usize;
                    return (segments[s * per..(s + 1) * per].to_vec(), vec![1.0; per], 1);
                }
                let nf = n as f64;
                let (rmin_f, rmax_f) = ((nf / RHO_DOMAIN.1).sqrt(), (nf / RHO_DOMAIN.0).sqrt());
                let mut verts = Vec::with_capacity(per + 1);
                for k in 0..=per {
                    let mut c = Vec3::ZERO;
                    let mut rbar = 0.0;
                    for &s in g {
                        let (p, r) = vert(s as usize, k);
                        c += p;
                        rbar += r;
                    }
                    c = c / nf;
                    rbar /= nf;
                    let mut cover = 0.0f64;
                    for &s in g {
                        let (p, r) = vert(s as usize, k);
                        cover = cover.max((p - c).length() + r);
                    }
                    let big_r = cover.clamp(rbar * rmin_f, rbar * rmax_f);
                    verts.push((c, big_r, rbar));
                }
                let mut segs = Vec::with_capacity(per);
                let mut rho = Vec::with_capacity(per);
                for k in 0..per {
                    let (p0, r0, a0) = verts[k];
                    let (p1, r1, a1) = verts[k + 1];
                    segs.push(Segment::new(p0, r0, p1, r1));
                    let d = (nf * (a0 * a0 + a1 * a1) / (r0 * r0 + r1 * r1)).clamp(RHO_DOMAIN.0, RHO_DOMAIN.1);
                    rho.push(d as f32);
                }
                (segs, rho, n as u32)
            })
            .collect()
    };
    let mut out = Aggregated { groups, ..Default::default() };
    out.segments.reserve(built.len() * per);
    for (s, r, n) in built {
        out.segments.extend(s);
        out.seg_rho.extend(r);
        out.strand_n.push(n);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_groups_cover_each_point_once() {
        let mut rng = bcsdf::sampling::Rng::new(3);
        let pts: Vec<Vec3> = (0..1001).map(|_| Vec3::new(rng.uniform(), rng.uniform(), rng.uniform())).collect();
        let g = group_by_root(&pts, 64);
        assert_eq!(g.len(), 16);
        let mut seen = vec![0u32; pts.len()];
        for grp in &g {
            assert!(!grp.is_empty() && grp.len() <= 64);
            for &i in grp {
                seen[i as usize] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
        // Deterministic.
        assert_eq!(g, group_by_root(&pts, 64));
    }

    /// Tapered strands on a grid, `per` segments each.
    fn strands(n: usize, per: usize, r: f64) -> Vec<Segment> {
        let mut rng = bcsdf::sampling::Rng::new(9);
        let mut out = Vec::new();
        for _ in 0..n {
            let root = Vec3::new(rng.uniform() * 0.01, 0.0, rng.uniform() * 0.01);
            let tilt = Vec3::new(rng.uniform() - 0.5, 2.0, rng.uniform() - 0.5).normalized() * (0.01 / per as f64);
            for k in 0..per {
                let (s0, s1) = (k as f64 / per as f64, (k + 1) as f64 / per as f64);
                out.push(Segment::new(root + tilt * k as f64, r * (1.0 - 0.7 * s0), root + tilt * (k + 1) as f64, r * (1.0 - 0.7 * s1)));
            }
        }
        out
    }

    #[test]
    fn aggregates_cover_every_strand_and_are_thicker_than_their_fibers() {
        let (n, per, r) = (1000, 4, 1e-4);
        let segs = strands(n, per, r);
        for k in [1usize, 8, 64] {
            let a = aggregate(0, &segs, n, k).unwrap();
            assert_eq!(a.strand_n.iter().map(|&x| x as usize).sum::<usize>(), n);
            assert_eq!(a.segments.len(), a.strand_n.len() * per);
            assert_eq!(a.seg_rho.len(), a.segments.len());
            let mut seen = vec![0; n];
            for (g, &m) in a.groups.iter().zip(&a.strand_n) {
                assert_eq!(g.len(), m as usize);
                g.iter().for_each(|&i| seen[i as usize] += 1);
            }
            assert!(seen.iter().all(|&c| c == 1), "K = {k}");
            for (i, s) in a.segments.iter().enumerate() {
                let m = a.strand_n[i / per];
                let kk = i % per;
                let (f0, f1) = (r * (1.0 - 0.7 * kk as f64 / per as f64), r * (1.0 - 0.7 * (kk + 1) as f64 / per as f64));
                assert!(s.r0 as f64 >= f0 * (1.0 - 1e-6) && s.r1 as f64 >= f1 * (1.0 - 1e-6), "K = {k}: {s:?}");
                let rho = a.seg_rho[i] as f64;
                if m > 1 {
                    assert!((RHO_DOMAIN.0 - 1e-6..=RHO_DOMAIN.1 + 1e-6).contains(&rho), "ρ = {rho}");
                } else {
                    assert_eq!(rho, 1.0);
                }
            }
        }
    }

    #[test]
    fn exit_crossings_are_fractions_of_the_mean_chord() {
        use std::f64::consts::PI;
        // Across the strand (along = 0) the mean chord is π R / 2.
        let r = 2e-3;
        assert_eq!(exit_crossing(0.0, r, 0.0), 0.0);
        assert!((exit_crossing(0.25 * PI * r, r, 0.0) - 0.5).abs() < 1e-12);
        assert_eq!(exit_crossing(10.0 * r, r, 0.0), 1.0);
        // Inclined rays have longer chords, down to 10 × at grazing and along the axis.
        let inclined = exit_crossing(0.25 * PI * r, r, 0.8);
        assert!((inclined - 0.5 * 0.6).abs() < 1e-12, "{inclined}");
        for along in [1.0, -1.0, 1.0 + 1e-12] {
            assert!((exit_crossing(0.25 * PI * r, r, along) - 0.05).abs() < 1e-9, "{along}");
        }
        // Degenerate inputs count as a full crossing, never NaN.
        for (t, radius, along) in [(f64::NAN, r, 0.0), (f64::INFINITY, r, 0.0), (1e-3, 0.0, 0.0), (1e-3, f64::NAN, 0.0), (-1.0, r, 0.0), (1e-3, r, f64::NAN)] {
            let c = exit_crossing(t, radius, along);
            assert!((0.0..=1.0).contains(&c), "({t}, {radius}, {along}) -> {c}");
        }
        assert_eq!(exit_crossing(-1.0, r, 0.0), 0.0);
        // A_d^c: a full crossing gives A_d, none passes, and c in between interpolates.
        assert_eq!(crossing_transmission(0.3, 1.0), 0.3);
        assert_eq!(crossing_transmission(0.3, 0.0), 1.0);
        assert!((crossing_transmission(0.25, 0.5) - 0.5).abs() < 1e-15);
        assert_eq!(crossing_transmission(0.0, 0.5), 0.0);
    }

    #[test]
    fn ragged_assets_are_named_errors() {
        let s = Segment::new(Vec3::ZERO, 0.1, Vec3::X, 0.1);
        let e = aggregate(2, &[s, s, s], 2, 8).unwrap_err();
        assert_eq!(e.to_string(), "fur asset 2: 3 segments are not 2 strands of equal segment count");
        assert_eq!(LodOptions { method: Method::Naive, group_size: 0, ..Default::default() }.validate().unwrap_err(), LodError::GroupSize(0));
    }

    #[test]
    fn level_choice_is_the_coarsest_fine_enough_level_and_monotone() {
        let widths = [1.0, 4.0, 16.0, 64.0];
        assert_eq!(choose_level(&widths, 1.0, 0.5, 0), 0);
        assert_eq!(choose_level(&widths, 1.0, 4.0, 0), 1);
        assert_eq!(choose_level(&widths, 1.0, 20.0, 0), 2);
        assert_eq!(choose_level(&widths, 0.5, 20.0, 0), 1);
        assert_eq!(choose_level(&widths, 1.0, 1e9, 0), 3);
        assert_eq!(choose_level(&widths, 1.0, 0.5, 2), 2);
        // Wider footprints and higher floors never choose a finer level.
        let mut last = 0;
        for i in 0..200 {
            let l = choose_level(&widths, 1.0, i as f64 * 0.5, 0);
            assert!(l >= last);
            last = l;
        }
        assert_eq!(selectable_levels(&widths, 1.0, (0.0, 5.0), None), vec![true, true, false, false]);
        assert_eq!(selectable_levels(&widths, 1.0, (0.0, 5.0), Some(2)), vec![true, true, true, false]);
        assert_eq!(selectable_levels(&widths, 1.0, (0.0, 100.0), None), vec![true; 4]);
        assert_eq!(selectable_levels(&widths, 1.0, (5.0, 17.0), None), vec![false, true, true, false]);
        assert_eq!(selectable_levels(&widths, 1.0, (5.0, 17.0), Some(3)), vec![false, true, true, true]);
    }

    #[test]
    fn morton_ranks_nest_the_groups_of_every_level() {
        let mut rng = bcsdf::sampling::Rng::new(5);
        let pts: Vec<Vec3> = (0..777).map(|_| Vec3::new(rng.uniform(), rng.uniform(), rng.uniform())).collect();
        let rank = morton_ranks(&pts);
        for k in [8usize, 64, 512] {
            for (g, members) in group_by_root(&pts, k).iter().enumerate() {
                for &m in members {
                    assert_eq!(ancestor_rank(rank[m as usize], k as u32) as usize, g, "K = {k}");
                }
            }
        }
    }
}
