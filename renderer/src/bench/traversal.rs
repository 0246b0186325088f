//! `renderer bench-bvh`: traversal throughput of a scene's BVH on camera, secondary and shadow
//! rays.

use crate::accel::Accel;
use crate::geometry::Ray;
use crate::scene::{Scene, Skip};
use bcsdf::sampling::Rng;
use bcsdf::Vec3;
use serde::Serialize;
use std::time::Instant;

/// Traversal throughput on a scene (see `renderer bench-bvh`).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct BenchResult {
    pub primary_per_s: f64,
    /// The same camera rays through the BVH and our primitive tests alone (`Accel::closest`,
    /// no hit record, no lights or planes): the traversal that `--bvh` chooses.
    pub primary_traversal_per_s: f64,
    pub primary_hit_fraction: f64,
    pub secondary_per_s: f64,
    pub shadow_per_s: f64,
    /// Mean BVH nodes visited (own BVH only, else 0) and primitives tested per primary ray.
    pub primary_nodes_per_ray: f64,
    pub primary_prims_per_ray: f64,
    /// Mean primitives tested per secondary (closest-hit) ray.
    pub secondary_prims_per_ray: f64,
    /// `--bvh embree`: Embree's own closest-hit throughput on the same primary and secondary
    /// rays, its curve roots accepted as they come (no test of ours, no skip rules: secondary
    /// rays start beyond the same four radii instead).
    pub embree_raw_primary_per_s: Option<f64>,
    pub embree_raw_secondary_per_s: Option<f64>,
}

/// Times `n` camera rays (closest hit), `n` secondary rays in uniform random directions from the
/// primary hits (closest hit) and `n` any-hit rays along the same directions, on the current
/// rayon pool (rays in chunks of 4096).
pub fn bench_traversal(scene: &Scene, n: usize) -> BenchResult {
    use rayon::prelude::*;
    let n = n.max(1);
    let chunk = 4096;
    let nchunks = n.div_ceil(chunk);
    let t0 = Instant::now();
    let hits: Vec<Vec<(Vec3, Skip)>> = (0..nchunks)
        .into_par_iter()
        .map(|c| {
            let mut rng = Rng::for_stream(99, c as u64);
            let mut out = Vec::new();
            for _ in c * chunk..((c + 1) * chunk).min(n) {
                let ray = scene.camera().ray(rng.uniform(), rng.uniform(), 1.0);
                if let Some(h) = scene.intersect(&ray, &Skip::NONE) {
                    let skip = scene.fiber_skip(&h);
                    out.push((h.p, skip));
                }
            }
            out
        })
        .collect();
    let primary_s = t0.elapsed().as_secs_f64();
    let primary_traversal_per_s = rays_per_s(n, 99, |rng, _| {
        let ray = scene.camera().ray(rng.uniform(), rng.uniform(), 1.0);
        let mut tmax = f64::INFINITY;
        scene.bvh().closest(&ray, &mut tmax, |id, tm| scene.test_prim(id, &ray, tm, &Skip::NONE)).is_some()
    });
    let hits: Vec<(Vec3, Skip)> = hits.into_iter().flatten().collect();
    let frac = hits.len() as f64 / n as f64;
    let secondary = |any: bool| -> f64 {
        if hits.is_empty() {
            return 0.0;
        }
        rays_per_s(n, 7, |rng, i| {
            let (p, skip) = hits[i % hits.len()];
            let ray = Ray::new(p, bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform()));
            if any { scene.occluded(&ray, f64::INFINITY, &skip) } else { scene.intersect(&ray, &skip).is_some() }
        })
    };
    let (mut nv, mut np) = (0u64, 0u64);
    let mut rng = Rng::new(5);
    let probe = 2000;
    for _ in 0..probe {
        let ray = scene.camera().ray(rng.uniform(), rng.uniform(), 1.0);
        let mut tmax = f64::INFINITY;
        match scene.bvh() {
            Accel::Sah4(b) => {
                let (_, a, c) = b.closest_counted(&ray, &mut tmax, |id, tm| scene.test_prim(id, &ray, tm, &Skip::NONE));
                nv += a;
                np += c;
            }
            _ => {
                // obvhs and Embree do not count nodes; count primitive tests only (Embree's are
                // the candidates its curve test hands to ours).
                scene.bvh().closest(&ray, &mut tmax, |id, tm| {
                    np += 1;
                    scene.test_prim(id, &ray, tm, &Skip::NONE)
                });
            }
        }
    }
    // Primitive tests of secondary rays (the rays that cross fur from inside it).
    let mut ns = 0u64;
    let mut rng = Rng::new(6);
    let probe_secondary = if hits.is_empty() { 0 } else { probe };
    for i in 0..probe_secondary {
        let (p, skip) = hits[i % hits.len()];
        let ray = Ray::new(p, bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform()));
        let mut tmax = f64::INFINITY;
        scene.bvh().closest(&ray, &mut tmax, |id, tm| {
            ns += 1;
            scene.test_prim(id, &ray, tm, &skip)
        });
    }
    let secondary_per_s = secondary(false);
    let shadow_per_s = secondary(true);
    let (embree_raw_primary_per_s, embree_raw_secondary_per_s) = embree_raw(scene, n, &hits);
    BenchResult {
        primary_per_s: n as f64 / primary_s.max(1e-9),
        primary_traversal_per_s,
        primary_hit_fraction: frac,
        secondary_per_s,
        shadow_per_s,
        primary_nodes_per_ray: nv as f64 / probe as f64,
        primary_prims_per_ray: np as f64 / probe as f64,
        secondary_prims_per_ray: ns as f64 / probe_secondary.max(1) as f64,
        embree_raw_primary_per_s,
        embree_raw_secondary_per_s,
    }
}

/// Embree's own throughput on the rays of [`bench_traversal`] (see
/// [`BenchResult::embree_raw_primary_per_s`]); `None` for the other backends.
#[cfg(feature = "embree")]
fn embree_raw(scene: &Scene, n: usize, hits: &[(Vec3, Skip)]) -> (Option<f64>, Option<f64>) {
    let Accel::Embree(e) = scene.bvh() else { return (None, None) };
    let primary = rays_per_s(n, 99, |rng, _| e.closest_raw(&scene.camera().ray(rng.uniform(), rng.uniform(), 1.0), 0.0).is_some());
    if hits.is_empty() {
        return (Some(primary), None);
    }
    let secondary = rays_per_s(n, 7, |rng, i| {
        let (p, skip) = hits[i % hits.len()];
        let d = bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform());
        let tnear = (skip.strand_t as f32).max(1e-6 * scene.scale() as f32);
        e.closest_raw(&Ray::new(p, d), tnear).is_some()
    });
    (Some(primary), Some(secondary))
}

/// Rays per second of `trace(rng, i)` for rays `i` in 0..n, in chunks of 4096 on the current
/// rayon pool, each chunk drawing from its own stream of `seed` (the rays of [`bench_traversal`]).
fn rays_per_s(n: usize, seed: u64, trace: impl Fn(&mut Rng, usize) -> bool + Sync) -> f64 {
    use rayon::prelude::*;
    let chunk = 4096;
    let t = Instant::now();
    let hits: usize = (0..n.div_ceil(chunk))
        .into_par_iter()
        .map(|c| {
            let mut rng = Rng::for_stream(seed, c as u64);
            (c * chunk..((c + 1) * chunk).min(n)).filter(|&i| trace(&mut rng, i)).count()
        })
        .sum();
    std::hint::black_box(hits);
    n as f64 / t.elapsed().as_secs_f64().max(1e-9)
}

#[cfg(not(feature = "embree"))]
fn embree_raw(_: &Scene, _: usize, _: &[(Vec3, Skip)]) -> (Option<f64>, Option<f64>) {
    (None, None)
}
