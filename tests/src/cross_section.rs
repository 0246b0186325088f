//! Cross-section statistics of aggregated strands: where the member fibers of a renderer
//! aggregate sit inside it. The simulator's bundles must look like these (issue 3), so this
//! measures, for the grouping of [`renderer::lod::group_strands`] (which follows the groom's
//! clumps where an asset has them), at every vertex of every group:
//! - the natural density ρ = N r̄² / R², with R the covering radius (largest distance of a member
//!   from the mean centreline, perpendicular to it, plus the member's radius), the renderer's own
//!   ([`renderer::lod::group_vertices`]);
//! - the radial profile: the members' distances s/R in ten equal-area rings of the covering disk
//!   (a uniform placement gives 10% per ring; clumping moves weight to the inner rings).

use bcsdf::Vec3;
use renderer::geometry::{v3, Segment};
use renderer::Scene;

/// Rings of equal area: ring i covers s/R ∈ [√(i/10), √((i+1)/10)).
pub const RINGS: usize = 10;

/// The strands of every fur asset of a reference scene, in strand order with their vertices
/// root first (the BVH build stores segments in leaf order; each strand is a chain of segments
/// whose end points coincide exactly, so the chain is re-linked from its root).
pub fn strands(scene: &Scene) -> Vec<Vec<Vec<(Vec3, f64)>>> {
    let mut by_strand: Vec<Vec<Segment>> = vec![Vec::new(); scene.strand_count() as usize];
    for (s, &id) in scene.strands().segments.iter().zip(&scene.strands().seg_strand) {
        by_strand[id as usize].push(*s);
    }
    scene
        .fur()
        .iter()
        .map(|a| {
            (a.first_strand..a.first_strand + a.strands)
                .map(|id| {
                    let segs = &by_strand[id as usize];
                    let is_end = |p: [f32; 3]| segs.iter().any(|o| o.p1 == p);
                    let mut cur = segs.iter().find(|s| !is_end(s.p0)).copied();
                    let mut verts = Vec::with_capacity(segs.len() + 1);
                    if let Some(s) = cur {
                        verts.push((v3(s.p0), s.r0 as f64));
                    }
                    while let Some(s) = cur {
                        verts.push((v3(s.p1), s.r1 as f64));
                        cur = segs.iter().find(|o| o.p0 == s.p1).copied();
                        if verts.len() > segs.len() + 1 {
                            break;
                        }
                    }
                    verts
                })
                .collect()
        })
        .collect()
}

/// Statistics of one grouping.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct CrossSection {
    pub group_size: usize,
    pub groups: usize,
    /// Strands left single (groups of one: strays, or a K of 1): rendered as fibers, not measured.
    pub singles: usize,
    /// Groups of more than one strand with at least one vertex outside [0.05, 0.6].
    pub clamped_groups: f64,
    /// Vertices measured (groups of more than one strand × vertices).
    pub samples: usize,
    /// Quantiles 10/50/90% of the natural density.
    pub rho_q10: f64,
    pub rho_median: f64,
    pub rho_q90: f64,
    /// Fraction of vertices whose natural density is below 0.05 (the network's floor) and
    /// above 0.6 (its ceiling): the renderer clamps those.
    pub below_floor: f64,
    pub above_ceiling: f64,
    /// Fraction of members per equal-area ring (sums to 1).
    pub rings: [f64; RINGS],
    /// Mean of (s/R)² over members: ½ for a uniform disk, ⅓ for the clumped 1 − (s/R)² profile.
    pub mean_s2: f64,
    /// Per vertex index along the strands (0 = root): (vertices, fraction below 0.05, fraction
    /// above 0.6). Says where along the strand the clamped vertices sit.
    pub by_vertex: Vec<(usize, f64, f64)>,
    /// Per fur asset (undercoat and guard hairs are separate assets): (vertices, fraction below,
    /// fraction above).
    pub by_asset: Vec<(usize, f64, f64)>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// The clump of every grown strand of every fur asset (None for unclumped assets).
pub fn clumps(scene: &Scene) -> Vec<Option<Vec<u32>>> {
    scene.fur().iter().map(|a| a.clumps.clone()).collect()
}

/// Measures the grouping of `assets` (from [`strands`]; their clumps from [`clumps`], or none)
/// into aggregates of about `k` strands; with `split_sparse` the renderer's rule that leaves the
/// strands of groups too sparse for the model as fibers ([`renderer::lod::split_sparse`]) applies
/// first to clumped assets, as it does in the renderer.
pub fn measure(assets: &[Vec<Vec<(Vec3, f64)>>], clumps: &[Option<Vec<u32>>], k: usize, split_sparse: bool) -> CrossSection {
    let mut rhos = Vec::new();
    let mut rings = [0.0f64; RINGS];
    let (mut s2, mut members) = (0.0, 0usize);
    let (mut groups, mut singles, mut multi, mut clamped) = (0, 0, 0usize, 0usize);
    // (vertices, below, above) per vertex index and per asset.
    let mut by_vertex: Vec<(usize, usize, usize)> = Vec::new();
    let mut by_asset: Vec<(usize, usize, usize)> = vec![(0, 0, 0); assets.len()];
    let (floor, ceiling) = bcsdf::aggregated::RHO_DOMAIN;
    for (asset, strands) in assets.iter().enumerate() {
        let roots: Vec<Vec3> = strands.iter().map(|s| s.first().map_or(Vec3::ZERO, |v| v.0)).collect();
        let ids = clumps.get(asset).and_then(|c| c.as_deref());
        let mut grouping = renderer::lod::group_strands(&roots, ids, k);
        if split_sparse && ids.is_some() {
            let vertices = strands.iter().map(Vec::len).min().unwrap_or(0);
            grouping = renderer::lod::split_sparse(grouping, vertices, |s, v| strands[s][v]);
        }
        for g in grouping {
            groups += 1;
            if g.len() < 2 {
                singles += g.len();
                continue;
            }
            let per = g.iter().map(|&i| strands[i as usize].len()).min().unwrap_or(0);
            let vert = |s: usize, v: usize| strands[s][v];
            let mut outside = false;
            for (v, gv) in renderer::lod::group_vertices(&g, per, &vert).iter().enumerate() {
                if gv.cover <= 0.0 {
                    continue;
                }
                let rho = gv.density(g.len());
                outside |= !(floor..=ceiling).contains(&rho);
                rhos.push(rho);
                if by_vertex.len() <= v {
                    by_vertex.resize(v + 1, (0, 0, 0));
                }
                for tally in [&mut by_vertex[v], &mut by_asset[asset]] {
                    tally.0 += 1;
                    tally.1 += (rho < floor) as usize;
                    tally.2 += (rho > ceiling) as usize;
                }
                for &i in &g {
                    let x = (gv.distance(strands[i as usize][v].0) / gv.cover).min(1.0);
                    rings[((x * x * RINGS as f64) as usize).min(RINGS - 1)] += 1.0;
                    s2 += x * x;
                    members += 1;
                }
            }
            multi += 1;
            clamped += outside as usize;
        }
    }
    rhos.sort_by(f64::total_cmp);
    let fractions = |t: &[(usize, usize, usize)]| -> Vec<(usize, f64, f64)> {
        t.iter().map(|&(n, b, c)| (n, b as f64 / n.max(1) as f64, c as f64 / n.max(1) as f64)).collect()
    };
    let total: f64 = rings.iter().sum();
    CrossSection {
        group_size: k,
        groups,
        singles,
        clamped_groups: clamped as f64 / multi.max(1) as f64,
        samples: rhos.len(),
        rho_q10: quantile(&rhos, 0.1),
        rho_median: quantile(&rhos, 0.5),
        rho_q90: quantile(&rhos, 0.9),
        below_floor: rhos.iter().filter(|&&r| r < floor).count() as f64 / rhos.len().max(1) as f64,
        above_ceiling: rhos.iter().filter(|&&r| r > ceiling).count() as f64 / rhos.len().max(1) as f64,
        rings: rings.map(|r| r / total.max(1.0)),
        mean_s2: s2 / members.max(1) as f64,
        by_vertex: fractions(&by_vertex),
        by_asset: fractions(&by_asset),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` parallel straight strands (along +y, 4 vertices) with roots uniform in a disk.
    fn disk_strands(n: usize, radius: f64, fiber_r: f64, seed: u64) -> Vec<Vec<(Vec3, f64)>> {
        let mut rng = bcsdf::sampling::Rng::new(seed);
        (0..n)
            .map(|_| {
                let (s, a) = (radius * rng.uniform().sqrt(), std::f64::consts::TAU * rng.uniform());
                (0..4).map(|k| (Vec3::new(s * a.cos(), k as f64 * 0.01, s * a.sin()), fiber_r)).collect()
            })
            .collect()
    }

    #[test]
    fn a_uniform_disk_has_flat_rings_and_its_own_density() {
        let (n, radius, r) = (4000, 0.01, 1e-5);
        let c = measure(&[disk_strands(n, radius, r, 3)], &[], n, false);
        assert_eq!((c.groups, c.samples), (1, 4));
        for (i, f) in c.rings.iter().enumerate() {
            assert!((f - 0.1).abs() < 0.015, "ring {i}: {f}");
        }
        assert!((c.mean_s2 - 0.5).abs() < 0.02, "{}", c.mean_s2);
        let want = n as f64 * r * r / (radius * radius);
        // The covering radius of a finite sample overshoots the disk slightly (centroid offset).
        assert!((c.rho_median / want - 1.0).abs() < 0.03, "{} vs {want}", c.rho_median);
        assert_eq!(c.below_floor, 1.0);
        assert_eq!(c.by_vertex, vec![(1, 1.0, 0.0); 4]);
        assert_eq!(c.by_asset, vec![(4, 1.0, 0.0)]);
        // As one clump the renderer would not aggregate it: below the floor everywhere (at any
        // part size: a uniform disk's density does not grow as it is cut), so almost all of its
        // strands stay fibers; what it keeps are the few pairs and triples that happen to lie close.
        let s = measure(&[disk_strands(n, radius, r, 3)], &[Some(vec![0; n])], n, true);
        assert!(s.singles > n * 3 / 4, "{} single", s.singles);
        assert_eq!(s.below_floor, 0.0);
        assert!(n - s.singles < 3 * (s.groups - s.singles), "the kept groups are pairs and triples");
    }

    #[test]
    fn single_strand_groups_are_not_measured() {
        let c = measure(&[disk_strands(5, 0.01, 1e-5, 1)], &[], 1, false);
        assert_eq!((c.groups, c.samples), (5, 0));
        assert!(c.rho_median.is_nan());
    }
}
