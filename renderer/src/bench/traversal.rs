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
    pub primary_hit_fraction: f64,
    pub secondary_per_s: f64,
    pub shadow_per_s: f64,
    /// Mean BVH nodes visited (own BVH only, else 0) and primitives tested per primary ray.
    pub primary_nodes_per_ray: f64,
    pub primary_prims_per_ray: f64,
    /// Mean primitives tested per secondary (closest-hit) ray.
    pub secondary_prims_per_ray: f64,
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
    let hits: Vec<(Vec3, Skip)> = hits.into_iter().flatten().collect();
    let frac = hits.len() as f64 / n as f64;
    let secondary = |any: bool| -> f64 {
        if hits.is_empty() {
            return 0.0;
        }
        let t = Instant::now();
        let count: usize = (0..nchunks)
            .into_par_iter()
            .map(|c| {
                let mut rng = Rng::for_stream(7, c as u64);
                let mut k = 0usize;
                for i in c * chunk..((c + 1) * chunk).min(n) {
                    let (p, skip) = hits[i % hits.len()];
                    let d = bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform());
                    let ray = Ray::new(p, d);
                    let hit = if any { scene.occluded(&ray, f64::INFINITY, &skip) } else { scene.intersect(&ray, &skip).is_some() };
                    k += hit as usize;
                }
                k
            })
            .sum();
        std::hint::black_box(count);
        n as f64 / t.elapsed().as_secs_f64().max(1e-9)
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
            Accel::Cw(_) => {
                // obvhs does not count nodes; count primitive tests only.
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
    BenchResult {
        primary_per_s: n as f64 / primary_s.max(1e-9),
        primary_hit_fraction: frac,
        secondary_per_s,
        shadow_per_s,
        primary_nodes_per_ray: nv as f64 / probe as f64,
        primary_prims_per_ray: np as f64 / probe as f64,
        secondary_prims_per_ray: ns as f64 / probe_secondary.max(1) as f64,
    }
}
