//! Aggregated strands: neighbouring strands of a fur asset grouped into aggregates of about K
//! strands along a Morton curve over their roots (or over their clumps, when the asset is
//! clumped), each drawn as one thick strand along the group's mean centreline.
//!
//! Invariants: every strand lands in exactly one group; without clumps the groups of every K are
//! cut from the same Morton order, so they nest ([`ancestor_rank`]); every aggregate covers its members' radii
//! and stores a density ρ inside the network's domain (a group of one is the strand unchanged,
//! N = 1, ρ = 1). The rules and their reasons: `docs/lod.md`.

use super::options::LodError;
use crate::geometry::{splat, v3, Segment};
use bcsdf::aggregated::RHO_DOMAIN;
use bcsdf::Vec3;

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

/// Groups points into runs of `k` along a Morton curve over their bounding box (`docs/lod.md`, "Grouping rule"). Every index appears exactly once; deterministic.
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

/// Groups strands into aggregates of about `k` that follow the groom (`docs/lod.md`, "Grouping
/// rule"): without clumps (`clumps` = None), runs of `k` along the Morton curve over the roots
/// ([`group_by_root`]). With clumps (each strand's clump id), clumps are visited along the
/// Morton curve over their mean roots and their members along the curve over theirs; a clump
/// of more than 1.5 `k` strands is cut into round(C / k) near-equal parts, smaller neighbouring
/// clumps are merged whole while that brings the group closer to `k`. Every strand appears
/// exactly once; deterministic.
pub fn group_strands(roots: &[Vec3], clumps: Option<&[u32]>, k: usize) -> Vec<Vec<u32>> {
    let k = k.max(1);
    let Some(ids) = clumps.filter(|c| c.len() == roots.len()) else { return group_by_root(roots, k) };
    if k == 1 {
        return group_by_root(roots, 1);
    }
    // Members per clump, in Morton order of their roots; strays (no clump) stay single fibers.
    let mut members: std::collections::BTreeMap<u32, Vec<u32>> = std::collections::BTreeMap::new();
    let mut groups = Vec::new();
    for (i, &c) in ids.iter().enumerate() {
        if c == crate::groom::NO_CLUMP {
            groups.push(vec![i as u32]);
        } else {
            members.entry(c).or_default().push(i as u32);
        }
    }
    let clumps: Vec<Vec<u32>> = members
        .into_values()
        .map(|m| {
            let pts: Vec<Vec3> = m.iter().map(|&i| roots[i as usize]).collect();
            group_by_root(&pts, 1).into_iter().map(|g| m[g[0] as usize]).collect()
        })
        .collect();
    let means: Vec<Vec3> = clumps.iter().map(|m| m.iter().fold(Vec3::ZERO, |a, &i| a + roots[i as usize]) / m.len() as f64).collect();
    let mut pending: Vec<u32> = Vec::new();
    let kf = k as f64;
    for order in group_by_root(&means, 1) {
        let m = &clumps[order[0] as usize];
        let c = m.len();
        if c as f64 > 1.5 * kf {
            if !pending.is_empty() {
                groups.push(std::mem::take(&mut pending));
            }
            let parts = (c as f64 / kf).round().max(1.0) as usize;
            cut_compact(m.clone(), parts, roots, &mut groups);
            continue;
        }
        let (now, merged) = (pending.len() as f64, (pending.len() + c) as f64);
        if !pending.is_empty() && (merged - kf).abs() > (now - kf).abs() {
            groups.push(std::mem::take(&mut pending));
        }
        pending.extend_from_slice(m);
        if pending.len() >= k {
            groups.push(std::mem::take(&mut pending));
        }
    }
    if !pending.is_empty() {
        groups.push(pending);
    }
    groups
}

/// Cuts `members` into `parts` near-equal parts of compact roots and appends them to `out`:
/// recursive median splits across the longest extent of the roots (a k-d tree). A run of the
/// Morton curve inside a clump can jump and leave a part in two pieces; these cuts cannot.
fn cut_compact(members: Vec<u32>, parts: usize, roots: &[Vec3], out: &mut Vec<Vec<u32>>) {
    cut_compact_by(members, parts, &|i: u32| roots[i as usize], out)
}

/// [`cut_compact`] with the roots given by `root(strand)`.
fn cut_compact_by(mut members: Vec<u32>, parts: usize, root: &impl Fn(u32) -> Vec3, out: &mut Vec<Vec<u32>>) {
    if parts <= 1 || members.len() < 2 {
        out.push(members);
        return;
    }
    let (lo, hi) = members.iter().map(|&i| root(i)).fold((splat(f64::INFINITY), splat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.min(p), hi.max(p)));
    let e = hi - lo;
    let axis = if e.x >= e.y && e.x >= e.z { 0 } else if e.y >= e.z { 1 } else { 2 };
    let key = |i: u32| {
        let p = root(i);
        [p.x, p.y, p.z][axis]
    };
    members.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    let left = parts / 2;
    let right = members.split_off(members.len() * left / parts);
    cut_compact_by(members, left, root, out);
    cut_compact_by(right, parts - left, root, out);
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

/// Median of `2 × max(r0, r1)` over the segments of the aggregated strands (`strand_n` > 1) of a
/// level (`segments` stored strand after strand, `strand_n` members each), or over every segment
/// when none is aggregated (0 for none). Strands a level leaves single (strays, sparse guard hairs)
/// are fibers, not the level's typical width.
pub fn median_width(segments: &[Segment], strand_n: &[u32]) -> f64 {
    let per = segments.len().checked_div(strand_n.len()).unwrap_or(0);
    let aggregated = |i: usize| per == 0 || strand_n.get(i / per).is_none_or(|&n| n > 1);
    let mut d: Vec<f32> = segments.iter().enumerate().filter(|(i, _)| aggregated(*i)).map(|(_, s)| 2.0 * s.r0.max(s.r1)).collect();
    if d.is_empty() {
        d = segments.iter().map(|s| 2.0 * s.r0.max(s.r1)).collect();
    }
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, f32::total_cmp);
    *m as f64
}

/// One vertex of a group's centreline: the members' centroid, the centreline's local direction
/// (central difference of the centroids, one-sided at the ends), the covering radius (largest
/// distance of a member from the centreline, perpendicular to it, plus the member's radius:
/// every member inside the thick cone however far along the axis its vertex lies, e.g. on a
/// shorter strand) and the members' mean radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupVertex {
    pub centre: Vec3,
    pub axis: Vec3,
    pub cover: f64,
    pub mean_radius: f64,
}

impl GroupVertex {
    /// Perpendicular distance of `p` from the centreline here.
    pub fn distance(&self, p: Vec3) -> f64 {
        let d = p - self.centre;
        if self.axis.is_finite() { (d - self.axis * d.dot(self.axis)).length() } else { d.length() }
    }

    /// The natural density of `n` members here, N r̄² / R² (0 for a zero cover).
    pub fn density(&self, n: usize) -> f64 {
        if self.cover > 0.0 { n as f64 * self.mean_radius * self.mean_radius / (self.cover * self.cover) } else { 0.0 }
    }
}

/// The `vertices` centreline vertices of group `g` (`vert(strand, k)`: position and radius of
/// vertex k, 0 = root).
pub fn group_vertices(g: &[u32], vertices: usize, vert: &impl Fn(usize, usize) -> (Vec3, f64)) -> Vec<GroupVertex> {
    let nf = g.len() as f64;
    let centres: Vec<(Vec3, f64)> = (0..vertices)
        .map(|k| {
            let (c, r) = g.iter().map(|&s| vert(s as usize, k)).fold((Vec3::ZERO, 0.0), |(c, r), (p, q)| (c + p, r + q));
            (c / nf, r / nf)
        })
        .collect();
    (0..vertices)
        .map(|k| {
            let (centre, mean_radius) = centres[k];
            let axis = (centres[(k + 1).min(vertices - 1)].0 - centres[k.saturating_sub(1)].0).normalized();
            let mut v = GroupVertex { centre, axis, cover: 0.0, mean_radius };
            v.cover = g.iter().map(|&s| vert(s as usize, k)).map(|(p, r)| v.distance(p) + r).fold(0.0f64, f64::max);
            v
        })
        .collect()
}

/// Splits every group too sparse for the aggregated model (`docs/lod.md`, "Grouping rule";
/// [`aggregate`] applies it to clumped assets): a group whose natural density N r̄² / R² lies
/// below the network's floor at any of its `vertices` vertices ([`SPARSE_FRACTION`]) (`vert(strand, k)`:
/// position and radius of vertex k) would be shrunk to the floor there, covering its members
/// only partly. It is cut into [`SPARSE_PARTS`] compact parts (as a big clump is cut), and each
/// part is kept if dense enough or split again; a sparse part under 16 strands sheds its
/// farthest members as single fibers until the rest is dense: two
/// merged clumps whose tips are apart become their clumps' parts, sparse guard hairs single
/// fibers. Order is kept; the parts take their group's place.
pub fn split_sparse(groups: Vec<Vec<u32>>, vertices: usize, vert: impl Fn(usize, usize) -> (Vec3, f64) + Sync) -> Vec<Vec<u32>> {
    use rayon::prelude::*;
    let split: Vec<Vec<Vec<u32>>> = groups.into_par_iter().map(|g| split_one(g, vertices, &vert)).collect();
    split.into_iter().flatten().collect()
}

/// Parts a sparse group is cut into before each part is checked again.
pub const SPARSE_PARTS: usize = 8;

/// A group is sparse when more than this fraction of its vertices lie below the network's floor:
/// 0, any vertex. Measured on `hamsters` (`cross_section`, K = 64 / 512): a majority rule keeps
/// 4.5 % / 12.6 % of aggregates with a clamped vertex; any-vertex keeps 0.2 % / 0.8 %, for 6 % /
/// 9 % more strands left single (195 629 / 209 967 of 2.82 M against 185 440 / 192 981).
pub const SPARSE_FRACTION: f64 = 0.0;

fn is_sparse(g: &[u32], vertices: usize, vert: &impl Fn(usize, usize) -> (Vec3, f64)) -> bool {
    if g.len() < 2 || vertices == 0 {
        return false;
    }
    let below = group_vertices(g, vertices, vert).iter().filter(|v| v.cover > 0.0 && v.density(g.len()) < RHO_DOMAIN.0).count();
    below as f64 > SPARSE_FRACTION * vertices as f64
}

fn split_one(g: Vec<u32>, vertices: usize, vert: &impl Fn(usize, usize) -> (Vec3, f64)) -> Vec<Vec<u32>> {
    if !is_sparse(&g, vertices, vert) {
        return vec![g];
    }
    if g.len() < 2 * SPARSE_PARTS {
        return peel(g, vertices, vert);
    }
    let roots = |i: u32| vert(i as usize, 0).0;
    let mut parts = Vec::new();
    cut_compact_by(g, SPARSE_PARTS, &roots, &mut parts);
    parts.into_iter().flat_map(|p| split_one(p, vertices, vert)).collect()
}

/// A small sparse group loses, one at a time, the member farthest out at its sparsest vertex
/// until the rest is dense enough (or one strand is left); the peeled members stay single
/// fibers. Cutting it into single strands instead would make fibers of a dense clump's part
/// because one guard hair or straggler lies far out.
fn peel(mut g: Vec<u32>, vertices: usize, vert: &impl Fn(usize, usize) -> (Vec3, f64)) -> Vec<Vec<u32>> {
    let mut singles = Vec::new();
    while is_sparse(&g, vertices, vert) {
        let gv = group_vertices(&g, vertices, vert);
        let n = g.len();
        let worst = (0..vertices).min_by(|&a, &b| gv[a].density(n).total_cmp(&gv[b].density(n))).unwrap_or(0);
        let far = |s: u32| {
            let (p, r) = vert(s as usize, worst);
            gv[worst].distance(p) + r
        };
        let out = (0..n).max_by(|&a, &b| far(g[a]).total_cmp(&far(g[b])).then(b.cmp(&a))).unwrap_or(0);
        singles.push(vec![g.remove(out)]);
    }
    let mut parts = vec![g];
    singles.sort();
    parts.extend(singles);
    parts
}

/// Aggregates `strands` strands of `per` segments each (stored strand after strand in
/// `segments`) into groups of about `k` ([`group_strands`]; `clumps`: each strand's clump, when
/// the asset is clumped) (`docs/lod.md`, "Aggregated strand").
pub fn aggregate(asset: usize, segments: &[Segment], strands: usize, k: usize, clumps: Option<&[u32]>) -> Result<Aggregated, LodError> {
    if strands == 0 {
        return Ok(Aggregated::default());
    }
    if !segments.len().is_multiple_of(strands) || segments.is_empty() {
        return Err(LodError::Ragged { asset, segments: segments.len(), strands });
    }
    let per = segments.len() / strands;
    let roots: Vec<Vec3> = (0..strands).map(|s| v3(segments[s * per].p0)).collect();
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
    let mut groups = group_strands(&roots, clumps, k);
    // Only groomed fur: its groups are compact, so a sparse one is a real sparse population
    // (guard hairs); an unclumped sparse fur is aggregated and shrunk as before.
    if clumps.is_some() {
        groups = split_sparse(groups, per + 1, vert);
    }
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
                let verts: Vec<(Vec3, f64, f64)> =
                    group_vertices(g, per + 1, &vert).iter().map(|v| (v.centre, v.cover.clamp(v.mean_radius * rmin_f, v.mean_radius * rmax_f), v.mean_radius)).collect();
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
    use super::super::options::{LodError, LodOptions, Method};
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
            let a = aggregate(0, &segs, n, k, None).unwrap();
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
    fn ragged_assets_are_named_errors() {
        let s = Segment::new(Vec3::ZERO, 0.1, Vec3::X, 0.1);
        let e = aggregate(2, &[s, s, s], 2, 8, None).unwrap_err();
        assert_eq!(e.to_string(), "fur asset 2: 3 segments are not 2 strands of equal segment count");
        assert_eq!(LodOptions { method: Method::Naive, group_size: 0, ..Default::default() }.validate().unwrap_err(), LodError::GroupSize(0));
    }

    #[test]
    fn clumped_groups_follow_the_clumps() {
        let mut rng = bcsdf::sampling::Rng::new(8);
        // 40 clumps of 3..=30 strands around clump centres on a line.
        let (mut roots, mut ids) = (Vec::new(), Vec::new());
        for c in 0..40u32 {
            let size = 3 + (rng.uniform() * 28.0) as usize;
            for _ in 0..size {
                roots.push(Vec3::new(c as f64 + 0.1 * rng.uniform(), 0.0, 0.1 * rng.uniform()));
                ids.push(c);
            }
        }
        let size_of = |c: u32| ids.iter().filter(|&&i| i == c).count();
        for k in [1usize, 8, 64] {
            let g = group_strands(&roots, Some(&ids), k);
            let mut seen = vec![0; roots.len()];
            g.iter().flatten().for_each(|&i| seen[i as usize] += 1);
            assert!(seen.iter().all(|&c| c == 1), "K = {k}");
            for grp in &g {
                let mut cs: Vec<u32> = grp.iter().map(|&i| ids[i as usize]).collect();
                cs.dedup();
                // A group is part of one clump or whole clumps.
                if cs.len() > 1 {
                    for c in &cs {
                        assert_eq!(grp.iter().filter(|&&i| ids[i as usize] == *c).count(), size_of(*c), "K = {k}");
                    }
                } else if k > 1 {
                    assert!(grp.len() as f64 <= 1.5 * k as f64 || grp.len() == size_of(cs[0]), "K = {k}: {}", grp.len());
                }
            }
            if k == 8 {
                // Big clumps are cut near K, small ones merged toward it.
                let mean = roots.len() as f64 / g.len() as f64;
                assert!((6.0..=12.0).contains(&mean), "{mean}");
            }
        }
        // Without clumps, the Morton runs.
        assert_eq!(group_strands(&roots, None, 8), group_by_root(&roots, 8));
    }

    #[test]
    fn big_clumps_are_cut_into_compact_parts() {
        // One clump of 4096 roots uniform in a unit square: cut at K = 64 into 64 parts whose
        // boxes tile it (a Morton run may jump across the square; a k-d cut cannot).
        let mut rng = bcsdf::sampling::Rng::new(12);
        let roots: Vec<Vec3> = (0..4096).map(|_| Vec3::new(rng.uniform(), 0.0, rng.uniform())).collect();
        let ids = vec![0u32; roots.len()];
        let g = group_strands(&roots, Some(&ids), 64);
        assert_eq!(g.len(), 64);
        let mut area = 0.0;
        for grp in &g {
            assert_eq!(grp.len(), 64);
            let (lo, hi) = grp.iter().map(|&i| roots[i as usize]).fold((splat(f64::INFINITY), splat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.min(p), hi.max(p)));
            let e = hi - lo;
            // Compact: no part spans more than a quarter of the square in either direction.
            assert!(e.x < 0.25 && e.z < 0.25, "{e:?}");
            area += e.x * e.z;
        }
        // The parts' boxes nearly tile the square without overlapping.
        assert!((0.8..=1.0).contains(&area), "{area}");
    }

    #[test]
    fn strays_stay_single_fibers() {
        let roots: Vec<Vec3> = (0..100).map(|i| Vec3::new(i as f64 * 1e-3, 0.0, 0.0)).collect();
        let ids: Vec<u32> = (0..100).map(|i| if i % 10 == 3 { crate::groom::NO_CLUMP } else { (i / 50) as u32 }).collect();
        let g = group_strands(&roots, Some(&ids), 8);
        for grp in &g {
            if grp.iter().any(|&i| ids[i as usize] == crate::groom::NO_CLUMP) {
                assert_eq!(grp.len(), 1, "a stray shares a group: {grp:?}");
            }
        }
        assert_eq!(g.iter().filter(|grp| grp.len() == 1).count(), 10);
        assert_eq!(g.iter().map(Vec::len).sum::<usize>(), 100);
    }

    /// Strands along +y of `len` with roots at `xs` (z = 0), 5 vertices, fiber radius `r`.
    fn parallel(xs: &[f64], lens: &[f64], r: f64) -> Vec<Vec<(Vec3, f64)>> {
        xs.iter().zip(lens).map(|(&x, &l)| (0..5).map(|k| (Vec3::new(x, l * k as f64 / 4.0, 0.0), r)).collect()).collect()
    }

    #[test]
    fn the_cover_is_perpendicular_to_the_centreline() {
        // Two strands on one line, of lengths 1 and 0.5: their vertices lie apart along the
        // axis only, so the cover is their radius, not half their distance.
        let s = parallel(&[0.0, 0.0], &[1.0, 0.5], 1e-3);
        let v = group_vertices(&[0, 1], 5, &|i, k| s[i][k]);
        for gv in &v {
            assert!((gv.cover - 1e-3).abs() < 1e-12, "{gv:?}");
            assert!((gv.density(2) - 2.0).abs() < 1e-9);
        }
        // Side by side, 0.02 apart: the cover reaches the far side of either.
        let s = parallel(&[0.0, 0.02], &[1.0, 1.0], 1e-3);
        let v = group_vertices(&[0, 1], 5, &|i, k| s[i][k]);
        assert!(v.iter().all(|gv| (gv.cover - 0.011).abs() < 1e-12 && (gv.axis - Vec3::Y).length() < 1e-12), "{v:?}");
    }

    #[test]
    fn sparse_groups_are_split_and_dense_ones_kept() {
        // 8 strands of radius 1e-3 packed within 0.01 (ρ ≈ 8e-6 / 1.1e-4 ≈ 0.07 > 0.05) and 8
        // spread over 1 (ρ ≈ 3e-5).
        let xs: Vec<f64> = (0..8).map(|i| i as f64 * 0.0025).chain((0..8).map(|i| 10.0 + i as f64 * 0.14)).collect();
        let s = parallel(&xs, &[1.0; 16], 1e-3);
        let groups = vec![(0..8).collect::<Vec<u32>>(), (8..16).collect()];
        let out = split_sparse(groups, 5, |i, k| s[i][k]);
        assert_eq!(out.len(), 9);
        assert_eq!(out[0], (0..8).collect::<Vec<u32>>());
        assert!(out[1..].iter().all(|g| g.len() == 1));
    }

    #[test]
    fn an_outlier_is_peeled_and_the_rest_kept() {
        // 8 strands packed within 0.0175 (dense) and one 0.5 away: the 9 are sparse together;
        // the outlier becomes a single fiber and the 8 stay one aggregate.
        let xs: Vec<f64> = (0..8).map(|i| i as f64 * 0.0025).chain([0.5]).collect();
        let s = parallel(&xs, &[1.0; 9], 1e-3);
        let out = split_sparse(vec![(0..9).collect()], 5, |i, k| s[i][k]);
        assert_eq!(out, vec![(0..8).collect::<Vec<u32>>(), vec![8]]);
    }

    #[test]
    fn merged_clumps_apart_fall_back_to_dense_parts() {
        // Two dense clumps of 64 straight strands (radius 1e-3, roots in disks of radius 0.012:
        // ρ ≈ 0.4 each), 1 apart, in one group: sparse as a whole, so it is cut into compact
        // parts, each inside one clump and dense (not 128 single fibers).
        let mut rng = bcsdf::sampling::Rng::new(4);
        let mut xs = Vec::new();
        let mut zs = Vec::new();
        for c in 0..2 {
            for _ in 0..64 {
                let (r, a) = (0.012 * rng.uniform().sqrt(), std::f64::consts::TAU * rng.uniform());
                xs.push(c as f64 + r * a.cos());
                zs.push(r * a.sin());
            }
        }
        let s: Vec<Vec<(Vec3, f64)>> = xs.iter().zip(&zs).map(|(&x, &z)| (0..5).map(|k| (Vec3::new(x, k as f64 * 0.25, z), 1e-3)).collect()).collect();
        let vert = |i: usize, k: usize| s[i][k];
        let out = split_sparse(vec![(0..128).collect()], 5, vert);
        assert_eq!(out.len(), SPARSE_PARTS, "{:?}", out.iter().map(Vec::len).collect::<Vec<_>>());
        for part in &out {
            assert_eq!(part.len(), 16);
            assert!(part.iter().all(|&i| (i < 64) == (part[0] < 64)), "a part spans both clumps");
            assert!(group_vertices(part, 5, &vert).iter().all(|v| v.density(16) >= RHO_DOMAIN.0));
        }
    }

    #[test]
    fn a_level_width_ignores_its_single_strands() {
        let fat = Segment::new(Vec3::ZERO, 1.0, Vec3::X, 1.0);
        let thin = Segment::new(Vec3::ZERO, 0.01, Vec3::X, 0.01);
        // One aggregate of 2 segments and three single strands of 2 segments each.
        let segs = [fat, fat, thin, thin, thin, thin, thin, thin];
        assert_eq!(median_width(&segs, &[8, 1, 1, 1]), 2.0);
        // Nothing aggregated: the fibers' width.
        assert!((median_width(&segs[2..], &[1, 1, 1]) - 0.02).abs() < 1e-6);
        assert_eq!(median_width(&[], &[]), 0.0);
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
