//! One path: from the camera through fur and surfaces, with NEE at every vertex and direct
//! transport of aggregated strands as null collisions.

use super::bsdf::{self, Bsdf, Bundle};
use super::mis::power_heuristic;
use super::nee::{next_event, ShadowOrigin};
use super::counters::Counters;
use super::settings::Settings;
use crate::geometry::Ray;
use crate::light::{sphere_cone, Light};
use crate::lod::ConeState;
use crate::scene::{HitKind, Line, LineStops, Scene, Skip};
use bcsdf::math::PI;
use bcsdf::sampling::Rng;
use bcsdf::{Rgb, Vec3};

/// Radiance along a camera ray.
pub fn trace(scene: &Scene, camera_ray: Ray, rng: &mut Rng, s: &Settings, c: &mut Counters) -> Rgb {
    let mut l = Rgb::ZERO;
    let mut beta = Rgb::ONE;
    let mut ray = camera_ray;
    let mut skip = Skip::NONE;
    let mut prev_pdf = 0.0; // 0: no MIS (camera ray)
    let mut prev_p = ray.o;
    let eps = 1e-9 * scene.scale();
    let mut bounces = 0u32;
    let network = scene.lod().method.uses_network();
    let lights = scene.lights();
    let bounce_floor = scene.levels().bounce_floor.unwrap_or(0);
    // The `lod` level choice's path state (unused by the other methods).
    let mut cone = ConeState::default();
    let mut coarsest_hit = 0u8;
    let mut sees_fur = None;
    c.paths += 1;
    c.camera_rays += 1;
    loop {
        // With aggregated strands, one query finds where the light along this straight line
        // interacts: the walls it passes are decided inside the traversal (null collisions of
        // direct transport, `Scene::intersect_line`).
        let (hit, passes, free) = if network {
            let mut stops = LineStops::new(rng.next_u64());
            let hit = scene.intersect_line(&Line { ray, skip }, cone, &mut stops);
            let (passes, free) = stops.passed.before(hit.map_or(f64::INFINITY, |h| h.t));
            (hit, passes, free)
        } else {
            (scene.intersect_cone(&ray, &skip, cone), 0, 0)
        };
        c.pass_throughs += passes;
        c.free_walls += free;
        // What the camera ray meets first (an aggregate it passes through counts as fur).
        if sees_fur.is_none() {
            sees_fur = Some(passes > 0 || hit.is_some_and(|h| matches!(h.kind, HitKind::Fiber { .. })));
        }
        let Some(hit) = hit else {
            if let Some(env) = lights.environment() {
                let le = env.radiance(ray.d);
                let w = if prev_pdf > 0.0 { power_heuristic(prev_pdf, lights.env_prob() / (4.0 * PI)) } else { 1.0 };
                l += beta * le * w;
            }
            break;
        };
        if let HitKind::Light(li) = hit.kind {
            if let Light::Sphere { sphere, radiance } = &lights.lights()[li as usize] {
                let w = if prev_pdf > 0.0 {
                    match sphere_cone(prev_p, sphere.center, sphere.radius) {
                        Some((pdf, _, _)) => power_heuristic(prev_pdf, lights.prob(li as usize) * pdf),
                        None => 1.0,
                    }
                } else {
                    1.0
                };
                l += beta * *radiance * w;
            }
            break;
        }
        if bounces >= s.max_depth {
            c.depth_limited_paths += 1;
            break;
        }
        bounces += 1;
        // Rays leaving this vertex: the path so far, at least this hit's level (levels never
        // decrease along a path) and, for the bounce rule, at least its floor.
        let out_cone = ConeState { path_len: cone.path_len + hit.t, floor: cone.floor.max(hit.level).max(bounce_floor) };
        if let HitKind::Fiber { .. } = hit.kind {
            c.level_hits[(hit.level as usize).min(3)] += 1;
            c.level_decreases += (hit.level < coarsest_hit) as u64;
            coarsest_hit = coarsest_hit.max(hit.level);
        }
        // Direct transport of an aggregated strand (A_d: light that crosses the bundle without
        // meeting a fiber) is a null collision: with probability A_d (A_d^c for a partial
        // crossing) the path goes straight on, unshaded and without a bounce, which the line
        // query has decided already; where it stopped, it scatters with the other components,
        // weighted 1/(1 − A_d). Shadow rays see the same walls as transmittance, so light
        // through semi-transparent aggregates is found by next-event estimation instead of by
        // chance.
        let bundle = Bundle::of(scene, &hit, network);
        let scatter_scale = if bundle.n_fibers > 1 { 1.0 / (1.0 - bundle.a_d) } else { 1.0 };
        let bsdf = bsdf::at_hit(scene, &hit, -ray.d, bundle, network, &s.measure, c);
        let (origin_for, spawn_skip) = match hit.kind {
            HitKind::Fiber { .. } => (None, scene.fiber_skip(&hit)),
            _ => {
                let n = if let Bsdf::Lambert { n, .. } = &bsdf { *n } else { hit.n };
                (Some(n), Skip { prim: hit.prim, ..Skip::NONE })
            }
        };
        let origin = |wi: Vec3| -> Vec3 {
            match origin_for {
                Some(n) => hit.p + n * (eps * (1.0 + hit.p.abs().max_component()) * n.dot(wi).signum()),
                None => hit.p,
            }
        };

        beta *= scatter_scale;
        let from = ShadowOrigin { spawn_skip, cone: out_cone, origin: &origin };
        if let Some(contribution) = next_event(scene, &hit, &bsdf, beta, &from, network, &s.measure, rng, c) {
            l += contribution;
        }

        // Continue the path.
        let Some((wi, weight, pdf)) = bsdf.sample(rng) else { break };
        beta *= weight;
        if !beta.is_finite() || beta.is_black() {
            break;
        }
        prev_pdf = pdf;
        prev_p = hit.p;
        if bounces > 1 {
            let m = beta.max_channel();
            if m < 1.0 {
                let q = (1.0 - m).max(0.0);
                if rng.uniform() < q {
                    break;
                }
                beta = beta / (1.0 - q);
            }
        }
        ray = Ray::new(origin(wi), wi);
        skip = spawn_skip;
        cone = out_cone;
        c.extension_rays += 1;
    }
    c.bounces += bounces as u64;
    if sees_fur == Some(true) {
        c.fur_paths += 1;
        c.fur_path_bounces += bounces as u64;
    }
    l
}
