//! Aggregated strands: neighbouring strands of a fur asset grouped into aggregates of about K
//! strands along a Morton curve over their roots (or over their clumps, when the asset is
//! clumped), each drawn as one thick strand along the group's mean centreline.
//!
//! Invariants: every strand lands in exactly one group; without clumps the groups of every K are
//! cut from the same Morton order, so they nest ([`ancestor_rank`]); every aggregate covers its members' radii
//! and stores a density ρ inside the network's domain (a group of one is the strand unchanged,
//! N = 1, ρ = 1). The rules and their reasons: `docs/lod.md`.

use super::options::LodError;
use crate::geometry::{v3, Segment};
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
    // Members per clump, in Morton order of their roots.
    let mut members: std::collections::BTreeMap<u32, Vec<u32>> = std::collections::BTreeMap::new();
    for (i, &c) in ids.iter().enumerate() {
        members.entry(c).or_default().push(i as u32);
    }
    let clumps: Vec<Vec<u32>> = members
        .into_values()
        .map(|m| {
            let pts: Vec<Vec3> = m.iter().map(|&i| roots[i as usize]).collect();
            group_by_root(&pts, 1).into_iter().map(|g| m[g[0] as usize]).collect()
        })
        .collect();
    let means: Vec<Vec3> = clumps.iter().map(|m| m.iter().fold(Vec3::ZERO, |a, &i| a + roots[i as usize]) / m.len() as f64).collect();
    let mut groups = Vec::new();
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
            for p in 0..parts {
                groups.push(m[p * c / parts..(p + 1) * c / parts].to_vec());
            }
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

/// Median of `2 × max(r0, r1)` over `segments` (0 for none).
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
    let groups = group_strands(&roots, clumps, k);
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
