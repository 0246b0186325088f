//! What one path vertex costs, split into its parts: path vertices recorded from `furball`
//! (camera hits and one sampled bounce), replayed as single-fiber hits and as aggregated hits.
//!
//! - `traversal`: one closest-hit query per recorded ray, on the reference scene (every strand)
//!   and on the aggregated scene (K = 8), each with its own recorded rays; and on the aggregated
//!   scene the line query a path makes, which decides the aggregates' null collisions inside the
//!   traversal;
//! - `single fiber`: prepare, eval and sample of the fur BCSDF at the aggregated scene's hits;
//! - `aggregated`: the network (three channels; per hit, and from the tables of `--inference
//!   cached`, the command line's default), the frame and its repair, eval and sample of the
//!   aggregated BCSDF at the same hits;
//! - `shadow`: the NEE shadow ray (any-hit on the reference; through aggregates on the aggregated
//!   scene, the one any-hit walk and, for comparison, closest-hit steps from wall to wall) toward
//!   the scene's lamp;
//! - `pass-through`: a closest hit from the hit onward, what a null collision cost when paths
//!   re-traced their ray after it (the line query makes none).
//!
//! Each figure is per vertex; compare within one run (the machine's load moves absolute times).
//! `FURLOD_BVH=sah4|obvhs|embree` names the traversal backend (default obvhs; `embree` needs
//! `--features embree`).

use bcsdf::aggregated::AggregatedFrame;
use bcsdf::sampling::Rng;
use bcsdf::Vec3;
use criterion::{criterion_group, criterion_main, Criterion};
use renderer::geometry::Ray;
use renderer::lod::{ConeState, InferenceMode, LodOptions, Method};
use renderer::material::Material;
use renderer::network::Outputs;
use renderer::scene::{Hit, HitKind, Line, LineStops, Scene, Skip};
use std::hint::black_box;

/// A recorded vertex: the ray that found it and its hit.
struct Vertex {
    ray: Ray,
    hit: Hit,
}

fn build(method: Method) -> Scene {
    build_with(method, InferenceMode::Inline)
}

fn build_with(method: Method, inference: InferenceMode) -> Scene {
    use clap::ValueEnum;
    let l = renderer::load("furball").unwrap();
    let bvh = match std::env::var("FURLOD_BVH") {
        Ok(v) => renderer::accel::BvhKind::from_str(&v, true).unwrap_or_else(|e| panic!("FURLOD_BVH={v}: {e}")),
        Err(_) => Default::default(),
    };
    Scene::build_lod(&l.spec, &l.name, &l.base_dir, bvh, LodOptions { method, group_size: 8, inference, ..Default::default() }).unwrap()
}

/// The fiber hits of camera rays and of one uniformly sampled bounce from each.
fn record(scene: &Scene, count: usize) -> Vec<Vertex> {
    let mut rng = Rng::new(3);
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < count && tries < 100 * count {
        tries += 1;
        let ray = scene.camera().ray(rng.uniform(), rng.uniform(), 1.0);
        let Some(hit) = scene.intersect(&ray, &Skip::NONE) else { continue };
        if !matches!(hit.kind, HitKind::Fiber { .. }) {
            continue;
        }
        let next = Ray::new(hit.p, bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform()));
        let skip = scene.fiber_skip(&hit);
        out.push(Vertex { ray, hit });
        if let Some(h2) = scene.intersect(&next, &skip).filter(|h| matches!(h.kind, HitKind::Fiber { .. })) {
            out.push(Vertex { ray: next, hit: h2 });
        }
    }
    out
}

/// The hit's shading frame (tangent, two normals) and `w` in it.
fn local(hit: &Hit, w: Vec3) -> Vec3 {
    let (y, z) = hit.n.orthonormal_basis();
    Vec3::new(w.dot(hit.n), w.dot(y), w.dot(z))
}

fn fur<'a>(scene: &'a Scene, hit: &Hit) -> &'a bcsdf::FurBcsdf {
    match &scene.materials()[hit.material as usize] {
        Material::Fur(f) => f,
        Material::Lambert(_) => unreachable!("recorded vertices are fiber hits"),
    }
}

fn bench(c: &mut Criterion) {
    let reference = build(Method::Reference);
    let aggregated = build(Method::Aggregated);
    let ref_vertices = record(&reference, 4000);
    let agg_vertices: Vec<Vertex> = record(&aggregated, 4000).into_iter().filter(|v| matches!(v.hit.kind, HitKind::Fiber { strand, .. } if aggregated.aggregate_of(strand, v.hit.prim).0 > 1)).collect();
    let lamp = Vec3::new(-0.05, 0.15, 0.1);
    let mut g = c.benchmark_group("vertex");
    let mut k = 0usize;
    let mut next = |n: usize| {
        k = (k + 1) % n;
        k
    };
    g.bench_function("traversal/reference", |b| b.iter(|| black_box(reference.intersect(&ref_vertices[next(ref_vertices.len())].ray, &Skip::NONE))));
    g.bench_function("traversal/aggregated", |b| b.iter(|| black_box(aggregated.intersect(&agg_vertices[next(agg_vertices.len())].ray, &Skip::NONE))));
    // What a path's query costs on the aggregated scene: the same rays, every aggregate wall's
    // null collision decided inside the traversal (no re-traced ray after a pass-through).
    let mut seeds = Rng::new(11);
    g.bench_function("traversal/aggregated (line query)", |b| b.iter(|| {
        let v = &agg_vertices[next(agg_vertices.len())];
        let mut stops = LineStops::new(seeds.next_u64());
        black_box(aggregated.intersect_line(&Line { ray: v.ray, skip: Skip::NONE }, ConeState::default(), &mut stops))
    }));

    // Shading inputs at the aggregated scene's hits.
    let shading: Vec<(Vec3, Vec3, u32, u32, f64, f64)> = agg_vertices
        .iter()
        .map(|v| {
            let HitKind::Fiber { strand, .. } = v.hit.kind else { unreachable!() };
            let (n, rho) = aggregated.aggregate_of(strand, v.hit.prim);
            let wo = local(&v.hit, -v.ray.d);
            let wi = local(&v.hit, (lamp - v.hit.p).normalized());
            (wo, wi, v.hit.material, n, rho, aggregated.direct_of(v.hit.prim))
        })
        .collect();
    let vertex = |i: usize| (&agg_vertices[i], &shading[i]);
    let mut rng = Rng::new(9);
    g.bench_function("single fiber/prepare", |b| b.iter(|| {
        let (v, s) = vertex(next(shading.len()));
        black_box(fur(&aggregated, &v.hit).prepare(s.0))
    }));
    g.bench_function("single fiber/prepare + eval", |b| b.iter(|| {
        let (v, s) = vertex(next(shading.len()));
        black_box(fur(&aggregated, &v.hit).prepare(s.0).eval_pdf(s.1))
    }));
    g.bench_function("single fiber/prepare + sample", |b| b.iter(|| {
        let (v, s) = vertex(next(shading.len()));
        black_box(fur(&aggregated, &v.hit).prepare(s.0).sample(rng.uniform4()))
    }));
    let theta = |wo: Vec3| wo.x.clamp(-1.0, 1.0).asin();
    let outputs: Vec<_> = (0..shading.len())
        .map(|i| {
            let (v, s) = vertex(i);
            match aggregated.network().outputs(fur(&aggregated, &v.hit), s.2, s.3, s.4, theta(s.0)) {
                Outputs::Network(o) | Outputs::Table(o) => o,
                Outputs::Refused => unreachable!("finite inputs"),
            }
        })
        .collect();
    g.bench_function("aggregated/inference (3 channels)", |b| b.iter(|| {
        let (v, s) = vertex(next(shading.len()));
        black_box(aggregated.network().outputs(fur(&aggregated, &v.hit), s.2, s.3, s.4, theta(s.0)))
    }));
    // The command line's default: the network's outputs tabulated over (ρ, θ_i) at scene build.
    let cached = build_with(Method::Aggregated, InferenceMode::Cached);
    g.bench_function("aggregated/inference (3 channels, cached)", |b| b.iter(|| {
        let (v, s) = vertex(next(shading.len()));
        black_box(cached.network().outputs(fur(&cached, &v.hit), s.2, s.3, s.4, theta(s.0)))
    }));
    g.bench_function("aggregated/frame + repair", |b| b.iter(|| {
        let i = next(shading.len());
        let (v, s) = vertex(i);
        black_box(AggregatedFrame::scattering(fur(&aggregated, &v.hit), s.5, s.0, &outputs[i]))
    }));
    g.bench_function("aggregated/frame + eval", |b| b.iter(|| {
        let i = next(shading.len());
        let (v, s) = vertex(i);
        black_box(AggregatedFrame::scattering(fur(&aggregated, &v.hit), s.5, s.0, &outputs[i]).eval_pdf(s.1))
    }));
    g.bench_function("aggregated/frame + sample", |b| b.iter(|| {
        let i = next(shading.len());
        let (v, s) = vertex(i);
        black_box(AggregatedFrame::scattering(fur(&aggregated, &v.hit), s.5, s.0, &outputs[i]).sample(rng.uniform4()))
    }));
    let shadow = |scene: &Scene, v: &Vertex| -> (Ray, f64, Skip) {
        let to = lamp - v.hit.p;
        let dist = to.length() - 0.03;
        (Ray::new(v.hit.p, to.normalized()), dist, scene.fiber_skip(&v.hit))
    };
    g.bench_function("shadow/reference (any hit)", |b| b.iter(|| {
        let v = &ref_vertices[next(ref_vertices.len())];
        let (r, d, sk) = shadow(&reference, v);
        black_box(reference.occluded(&r, d, &sk))
    }));
    g.bench_function("shadow/aggregated (one walk)", |b| b.iter(|| {
        let v = &agg_vertices[next(agg_vertices.len())];
        let (r, d, sk) = shadow(&aggregated, v);
        black_box(renderer::integrator::transmittance(&aggregated, &r, d, &sk, ConeState::default(), &mut rng))
    }));
    g.bench_function("shadow/aggregated (stepped)", |b| b.iter(|| {
        let v = &agg_vertices[next(agg_vertices.len())];
        let (r, d, sk) = shadow(&aggregated, v);
        black_box(renderer::integrator::transmittance_stepped(&aggregated, &r, d, &sk, ConeState::default(), &mut rng))
    }));
    // The path's query after an aggregated hit (the line query from the fiber, its own strand
    // skipped up to `strand_t`): what a bounce's traversal costs in `aggregated` and `lod`.
    g.bench_function("traversal/aggregated (line query, leaving a hit)", |b| b.iter(|| {
        let v = &agg_vertices[next(agg_vertices.len())];
        let mut stops = LineStops::new(seeds.next_u64());
        let line = Line { ray: Ray::new(v.hit.p, v.ray.d), skip: aggregated.fiber_skip(&v.hit) };
        black_box(aggregated.intersect_line(&line, ConeState::default(), &mut stops))
    }));
    g.bench_function("pass-through/aggregated", |b| b.iter(|| {
        let v = &agg_vertices[next(agg_vertices.len())];
        black_box(aggregated.intersect(&Ray::new(v.hit.p, v.ray.d), &aggregated.fiber_skip(&v.hit)))
    }));
    g.finish();
    eprintln!("recorded {} reference and {} aggregated (N > 1) vertices", ref_vertices.len(), agg_vertices.len());
}

fn quick() -> Criterion {
    use std::time::Duration;
    Criterion::default().sample_size(20).measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(300))
}

criterion_group! { name = benches; config = quick(); targets = bench }
criterion_main!(benches);
