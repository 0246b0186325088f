//! The integrator: unidirectional path tracing with next-event estimation and multiple
//! importance sampling (power heuristic), Russian roulette, rayon over tiles.
//!
//! Conventions (see the README, "Integrator"):
//! - Fibers are shaded with the far-field BCSDF in the local frame of the hit segment (tangent =
//!   +x, the azimuthal reference is an arbitrary perpendicular). `eval` includes the fiber cosine,
//!   so neither NEE nor the path weight multiplies by a cosine at fibers; Lambertian surfaces use
//!   the usual `|n·ω_i|`.
//! - Every pixel owns a random stream `Rng::for_stream(seed, y·width + x)`; pixels do not share
//!   state and each pixel's samples are summed in a fixed order, so the image is bit-identical for
//!   any thread count and tile schedule.
//! - `max_depth` counts scattering events; a path that reaches it is cut (the only bias). Russian
//!   roulette from the second bounce on kills with probability `max(0, 1 − max channel of the
//!   throughput)` and divides the survivors' throughput by the survival probability (unbiased).

use crate::geometry::Ray;
use crate::scene::{ConeState, HitKind, Light, Material, Scene, Skip};
use bcsdf::math::{PI, TAU};
use bcsdf::sampling::Rng;
use crate::lod::{InferenceMode, Method};
use bcsdf::aggregated::{direct_transmission, AggregatedFrame};
use bcsdf::{FurFrame, Rgb, Vec3};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Render settings.
#[derive(Clone, Debug)]
pub struct Settings {
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub seed: u64,
    /// Tile edge in pixels.
    pub tile: u32,
}

impl Default for Settings {
    fn default() -> Self {
        Settings { width: 256, height: 256, spp: 16, max_depth: 256, seed: 0, tile: 16 }
    }
}

/// Counters gathered while rendering.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Counters {
    pub camera_rays: u64,
    pub extension_rays: u64,
    pub shadow_rays: u64,
    pub paths: u64,
    /// Scattering events, summed over paths.
    pub bounces: u64,
    /// Paths cut by `max_depth`.
    pub depth_limited_paths: u64,
    /// Samples dropped because they were not finite (should stay 0).
    pub invalid_samples: u64,
    /// `aggregated`: hits shaded with the aggregated BCSDF (one network evaluation of the three
    /// colour channels each).
    pub network_calls: u64,
    /// `aggregated`: network refusals (non-finite inputs); those hits use the single fiber.
    pub inference_errors: u64,
    /// `aggregated`: hits whose network outputs the repair rule had to change: values moved into
    /// their ranges (or non-finite ones replaced), and energies scaled down to keep the total ≤ 1.
    pub repaired_range_hits: u64,
    pub repaired_energy_hits: u64,
    /// `--inference cached`: hits shaded from the tables (also counted in `network_calls`).
    pub table_lookups: u64,
    /// Fur hits per LoD level (index = level; everything is level 0 without `lod`).
    pub level_hits: [u64; 4],
    /// Fur hits at a finer level than an earlier fur hit of the same path (the transition rule
    /// forbids it: always 0, checked by the tests).
    pub level_decreases: u64,
    /// `aggregated` / `lod`: hits on aggregated strands that passed straight through (direct
    /// transport, a null collision: no shading, no bounce).
    pub pass_throughs: u64,
}

impl Counters {
    fn add(&mut self, o: &Counters) {
        self.camera_rays += o.camera_rays;
        self.extension_rays += o.extension_rays;
        self.shadow_rays += o.shadow_rays;
        self.paths += o.paths;
        self.bounces += o.bounces;
        self.depth_limited_paths += o.depth_limited_paths;
        self.invalid_samples += o.invalid_samples;
        self.network_calls += o.network_calls;
        self.inference_errors += o.inference_errors;
        self.repaired_range_hits += o.repaired_range_hits;
        self.repaired_energy_hits += o.repaired_energy_hits;
        self.table_lookups += o.table_lookups;
        self.level_decreases += o.level_decreases;
        self.pass_throughs += o.pass_throughs;
        for l in 0..4 {
            self.level_hits[l] += o.level_hits[l];
        }
    }
    pub fn rays(&self) -> u64 {
        self.camera_rays + self.extension_rays + self.shadow_rays
    }
}

/// The rendered image and what it cost.
#[derive(Clone, Debug)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// Mean radiance per pixel, row-major, y down.
    pub pixels: Vec<Rgb>,
    /// Variance of each pixel's mean (of the channel mean), for noise-aware tests.
    pub variance: Vec<f64>,
    /// Whether the pixel was rendered (false only after an interruption).
    pub done: Vec<bool>,
    pub counters: Counters,
    pub tiles_done: u32,
    pub tiles_total: u32,
    pub interrupted: bool,
    pub render_s: f64,
}

fn power_heuristic(a: f64, b: f64) -> f64 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 && (a2 + b2).is_finite() { a2 / (a2 + b2) } else if a > b { 1.0 } else { 0.0 }
}

fn uniform_sphere(u0: f64, u1: f64) -> Vec3 {
    let z = 1.0 - 2.0 * u0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = TAU * u1;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Solid angle pdf of cone-sampling a sphere seen from `p`, or None when `p` is inside.
fn sphere_cone(p: Vec3, c: Vec3, r: f64) -> Option<(f64, f64, Vec3)> {
    let dv = c - p;
    let d2 = dv.length_squared();
    let r2 = r * r;
    if !(d2 > r2 * (1.0 + 1e-9)) {
        return None;
    }
    let sin2 = r2 / d2;
    let cos_max = (1.0 - sin2).max(0.0).sqrt();
    // 1 − cos θmax computed without cancellation.
    let one_minus = sin2 / (1.0 + cos_max);
    let pdf = 1.0 / (TAU * one_minus);
    Some((pdf, cos_max, dv / d2.sqrt()))
}

/// Shading at one vertex (a stack value per vertex: boxing the large variant would allocate).
#[allow(clippy::large_enum_variant)]
enum Bsdf<'a> {
    Lambert { albedo: Rgb, n: Vec3 },
    /// The fur BCSDF prepared once for this vertex's `wo` (eval, pdf and sample reuse it).
    Fur { f: FurFrame<'a>, u: Vec3, y: Vec3, z: Vec3 },
    /// The aggregated BCSDF prepared for this vertex (network outputs at θ_i of `wo`).
    Agg { f: AggregatedFrame<'a>, u: Vec3, y: Vec3, z: Vec3 },
}

impl Bsdf<'_> {
    fn local(u: Vec3, y: Vec3, z: Vec3, w: Vec3) -> Vec3 {
        Vec3::new(w.dot(u), w.dot(y), w.dot(z))
    }
    /// f · cos (for fibers, the BCSDF's own cosine) and the solid-angle pdf of sampling `wi`.
    fn eval_pdf(&self, wi: Vec3) -> (Rgb, f64) {
        match self {
            Bsdf::Lambert { albedo, n } => {
                let c = n.dot(wi);
                if c <= 0.0 { (Rgb::ZERO, 0.0) } else { (*albedo * (c / PI), c / PI) }
            }
            Bsdf::Fur { f, u, y, z } => {
                f.eval_pdf(Self::local(*u, *y, *z, wi))
            }
            Bsdf::Agg { f, u, y, z } => f.eval_pdf(Self::local(*u, *y, *z, wi)),
        }
    }
    /// (wi, weight = f·cos/pdf, pdf).
    fn sample(&self, rng: &mut Rng) -> Option<(Vec3, Rgb, f64)> {
        match self {
            Bsdf::Lambert { albedo, n } => {
                let (u0, u1) = (rng.uniform(), rng.uniform());
                let r = u0.sqrt();
                let phi = TAU * u1;
                let (t, b) = n.orthonormal_basis();
                let cz = (1.0 - u0).max(0.0).sqrt();
                let wi = (t * (r * phi.cos()) + b * (r * phi.sin()) + *n * cz).normalized();
                let c = n.dot(wi);
                if c <= 0.0 {
                    return None;
                }
                Some((wi, *albedo, c / PI))
            }
            Bsdf::Fur { f, u, y, z } => {
                let s = f.sample(rng.uniform4())?;
                if !(s.pdf > 0.0) || !s.pdf.is_finite() {
                    return None;
                }
                let wi = (*u * s.wi.x + *y * s.wi.y + *z * s.wi.z).normalized();
                Some((wi, s.weight(), s.pdf))
            }
            Bsdf::Agg { f, u, y, z } => {
                let s = f.sample(rng.uniform4())?;
                if !(s.pdf > 0.0) || !s.pdf.is_finite() {
                    return None;
                }
                let wi = (*u * s.wi.x + *y * s.wi.y + *z * s.wi.z).normalized();
                Some((wi, s.weight(), s.pdf))
            }
        }
    }
}

/// Switches for measuring what the skips save (`README`, "Skips"); read once per process from
/// the environment, all off by default.
#[derive(Clone, Copy, Debug, Default)]
pub struct MeasureSwitches {
    /// `FURLOD_NETWORK_AT_N1=1`: call the network also on aggregated-method strands with N = 1.
    pub network_at_n1: bool,
    /// `FURLOD_SHADOW_CLOSEST=1`: shadow rays find the closest hit and build its hit record
    /// (what shading work on shadow rays would start with) instead of an any-hit query.
    pub shadow_closest: bool,
}

pub fn measure_switches() -> MeasureSwitches {
    static S: std::sync::OnceLock<MeasureSwitches> = std::sync::OnceLock::new();
    *S.get_or_init(|| {
        let on = |k: &str| std::env::var(k).is_ok_and(|v| v == "1");
        MeasureSwitches { network_at_n1: on("FURLOD_NETWORK_AT_N1"), shadow_closest: on("FURLOD_SHADOW_CLOSEST") }
    })
}

/// Radiance along a camera ray. Returns (radiance, bounces, depth limited).
pub fn trace(scene: &Scene, camera_ray: Ray, rng: &mut Rng, max_depth: u32, c: &mut Counters) -> Rgb {
    let mut l = Rgb::ZERO;
    let mut beta = Rgb::ONE;
    let mut ray = camera_ray;
    let mut skip = Skip::NONE;
    let mut prev_pdf = 0.0; // 0: no MIS (camera ray)
    let mut prev_p = ray.o;
    let nl = scene.lights.len();
    let eps = 1e-9 * scene.scale;
    let mut bounces = 0u32;
    let switches = measure_switches();
    let network = matches!(scene.lod.method, Method::Aggregated | Method::Lod);
    // The `lod` level choice's path state (unused by the other methods).
    let mut cone = ConeState::default();
    let mut coarsest_hit = 0u8;
    c.paths += 1;
    c.camera_rays += 1;
    loop {
        let hit = scene.intersect_cone(&ray, &skip, cone);
        let Some(hit) = hit else {
            if let Some(env) = &scene.environment {
                let le = env.radiance(ray.d);
                let p_env = scene.env_light.map_or(0.0, |i| scene.light_prob[i]);
                let w = if prev_pdf > 0.0 { power_heuristic(prev_pdf, p_env / (4.0 * PI)) } else { 1.0 };
                l += beta * le * w;
            }
            break;
        };
        if let HitKind::Light(li) = hit.kind {
            if let Light::Sphere { sphere, radiance } = &scene.lights[li as usize] {
                let w = if prev_pdf > 0.0 {
                    match sphere_cone(prev_p, sphere.center, sphere.radius) {
                        Some((pdf, _, _)) => power_heuristic(prev_pdf, scene.light_prob[li as usize] * pdf),
                        None => 1.0,
                    }
                } else {
                    1.0
                };
                l += beta * *radiance * w;
            }
            break;
        }
        if bounces >= max_depth {
            c.depth_limited_paths += 1;
            break;
        }
        bounces += 1;
        // Rays leaving this vertex: the path so far, at least this hit's level (levels never
        // decrease along a path) and, for the bounce rule, at least its floor.
        let out_cone = ConeState {
            path_len: cone.path_len + hit.t,
            floor: cone.floor.max(hit.level).max(scene.lod_bounce_floor.unwrap_or(0)),
        };
        if let HitKind::Fiber { .. } = hit.kind {
            c.level_hits[(hit.level as usize).min(3)] += 1;
            c.level_decreases += (hit.level < coarsest_hit) as u64;
            coarsest_hit = coarsest_hit.max(hit.level);
        }
        // Direct transport of an aggregated strand (A_d: light that crosses the bundle without
        // meeting a fiber) is a null collision: with probability A_d the path goes straight on,
        // unshaded and without a bounce; otherwise it scatters with the other components,
        // weighted 1/(1 − A_d). Shadow rays see the same A_d as transmittance (`transmittance`),
        // so light through semi-transparent aggregates is found by next-event estimation instead
        // of by chance.
        // (N, ρ, A_d) of the hit strand; N = 1 for single fibers and the other methods.
        let (n_fibers, rho, a_d) = match hit.kind {
            HitKind::Fiber { strand, .. } if network => {
                let (n, rho) = scene.aggregate_of(strand, hit.prim);
                (n, rho, if n > 1 { direct_transmission(n as f64, rho) } else { 0.0 })
            }
            _ => (1, 1.0, 0.0),
        };
        let mut scatter_scale = 1.0;
        if n_fibers > 1 {
            // A ray leaving a bundle it started in crosses only part of it (`crate::lod`).
            let pass = crate::lod::crossing_transmission(a_d, hit.crossing);
            if rng.uniform() < pass {
                bounces -= 1;
                c.pass_throughs += 1;
                c.extension_rays += 1;
                cone = ConeState { path_len: cone.path_len + hit.t, floor: cone.floor.max(hit.level) };
                skip = scene.fiber_skip(&hit);
                ray = Ray::new(hit.p, ray.d);
                continue;
            }
            scatter_scale = 1.0 / (1.0 - a_d);
        }
        let wo = -ray.d;
        let bsdf = match &scene.materials[hit.material as usize] {
            Material::Lambert(a) => Bsdf::Lambert { albedo: *a, n: if hit.n.dot(wo) < 0.0 { -hit.n } else { hit.n } },
            Material::Fur(f) => {
                let (y, z) = hit.n.orthonormal_basis();
                let wo_local = Bsdf::local(hit.n, y, z, wo);
                // N = 1 is the single fiber: no network call (unless measuring that skip).
                let outputs = if n_fibers > 1 || (network && switches.network_at_n1 && matches!(hit.kind, HitKind::Fiber { .. })) {
                    // θ_i of the conditioning direction (the network input), one lane per channel.
                    let theta = wo_local.x.clamp(-1.0, 1.0).asin();
                    let theta = if theta.is_finite() { theta } else { 0.0 };
                    let cached = if scene.lod.inference == InferenceMode::Cached {
                        scene.inference_tables.lookup(hit.material, n_fibers, rho, theta)
                    } else {
                        None
                    };
                    if cached.is_some() {
                        c.table_lookups += 1;
                        cached
                    } else {
                        match scene.model.predict_rgb(f.params(), rho, n_fibers as f64, theta) {
                            Ok(o) => Some(o),
                            Err(_) => {
                                c.inference_errors += 1;
                                None
                            }
                        }
                    }
                } else {
                    None
                };
                match outputs {
                    Some(o) => {
                        c.network_calls += 1;
                        // Borrows the material's fiber model: no per-hit copy.
                        // Repaired against the real A_d; the direct part was decided above.
                        let frame = AggregatedFrame::new(f, a_d, wo_local, &o).without_direct();
                        let r = frame.repairs();
                        c.repaired_range_hits += (r.clamped + r.non_finite > 0) as u64;
                        c.repaired_energy_hits += (r.energy_scaled > 0) as u64;
                        Bsdf::Agg { f: frame, u: hit.n, y, z }
                    }
                    None => Bsdf::Fur { f: f.prepare(wo_local), u: hit.n, y, z },
                }
            }
        };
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

        // Next-event estimation.
        let ul = rng.uniform() * scene.light_cdf[nl - 1];
        let li_index = scene.light_cdf.partition_point(|&c| c <= ul).min(nl - 1);
        let p_sel = scene.light_prob[li_index];
        let (u0, u1) = (rng.uniform(), rng.uniform());
        let light_sample: Option<(Vec3, Rgb, f64, f64, bool)> = match &scene.lights[li_index] {
            Light::Directional { to_light, irradiance } => Some((*to_light, *irradiance, 1.0, f64::INFINITY, true)),
            Light::Environment => {
                let wi = uniform_sphere(u0, u1);
                let env = scene.environment.as_ref().expect("environment light without environment");
                Some((wi, env.radiance(wi), 1.0 / (4.0 * PI), f64::INFINITY, false))
            }
            Light::Sphere { sphere, radiance } => sphere_cone(hit.p, sphere.center, sphere.radius).map(|(pdf, cos_max, axis)| {
                let cos_t = 1.0 - u0 * (1.0 - cos_max);
                let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
                let phi = TAU * u1;
                let (t, b) = axis.orthonormal_basis();
                let wi = (t * (sin_t * phi.cos()) + b * (sin_t * phi.sin()) + axis * cos_t).normalized();
                let r = Ray::new(hit.p, wi);
                let dist = sphere
                    .intersect(&r, 0.0, f64::INFINITY)
                    .unwrap_or_else(|| ((sphere.center - hit.p).length_squared() - sphere.radius * sphere.radius).max(0.0).sqrt());
                (wi, *radiance, pdf, dist, false)
            }),
        };
        if let Some((wi, le, pdf, dist, delta)) = light_sample {
            if !le.is_black() {
                let (f, bpdf) = bsdf.eval_pdf(wi);
                if !f.is_black() {
                    c.shadow_rays += 1;
                    let sray = Ray::new(origin(wi), wi);
                    let tmax = if dist.is_finite() { dist * (1.0 - 1e-9) } else { f64::INFINITY };
                    let visible = if network {
                        transmittance(scene, &sray, tmax, &spawn_skip, out_cone, rng)
                    } else if switches.shadow_closest {
                        let blocked = scene.intersect_cone(&sray, &spawn_skip, out_cone).is_some_and(|h| h.t < tmax && !matches!(h.kind, HitKind::Light(_)));
                        if blocked { 0.0 } else { 1.0 }
                    } else if scene.occluded_cone(&sray, tmax, &spawn_skip, out_cone) {
                        0.0
                    } else {
                        1.0
                    };
                    if visible > 0.0 {
                        let lpdf = p_sel * pdf;
                        let w = if delta { 1.0 } else { power_heuristic(lpdf, bpdf) };
                        l += beta * f * le * (visible * w / lpdf);
                    }
                }
            }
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
    l
}

/// Fraction of light that crosses `ray` up to `tmax`: 0 at an opaque hit, else the product of
/// A_d(N, ρ) over the aggregated strands crossed (their direct transport; see `trace`). Closest-hit
/// steps instead of one any-hit query, so only the methods with aggregated strands use it. Once
/// the product falls below [`TRANSMITTANCE_ROULETTE`] each further crossing plays Russian
/// roulette (survive with probability ½, weight × 2): unbiased, and a shadow ray through dense fur
/// stops after a few crossings instead of walking through all of them.
fn transmittance(scene: &Scene, ray: &Ray, tmax: f64, skip: &Skip, cone: ConeState, rng: &mut Rng) -> f64 {
    let (mut tr, mut travelled) = (1.0, 0.0);
    let (mut r, mut sk, mut cn) = (*ray, *skip, cone);
    loop {
        let Some(h) = scene.intersect_cone(&r, &sk, cn) else { return tr };
        if travelled + h.t >= tmax || matches!(h.kind, HitKind::Light(_)) {
            return tr;
        }
        let HitKind::Fiber { strand, .. } = h.kind else { return 0.0 };
        let (n, rho) = scene.aggregate_of(strand, h.prim);
        if n <= 1 {
            return 0.0;
        }
        tr *= crate::lod::crossing_transmission(direct_transmission(n as f64, rho), h.crossing);
        if tr < TRANSMITTANCE_ROULETTE {
            if rng.uniform() < 0.5 {
                return 0.0;
            }
            tr *= 2.0;
        }
        travelled += h.t;
        cn = ConeState { path_len: cn.path_len + h.t, floor: cn.floor.max(h.level) };
        sk = scene.fiber_skip(&h);
        r = Ray::new(h.p, r.d);
    }
}

/// Shadow-ray transmittance below which crossings play Russian roulette (see `transmittance`).
const TRANSMITTANCE_ROULETTE: f64 = 0.1;

struct TileOut {
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    sum: Vec<Rgb>,
    var: Vec<f64>,
    counters: Counters,
}

/// Renders `scene` on the current rayon pool. `cancel` stops scheduling new tiles (tiles in
/// flight finish); `on_tile` is called after each finished tile (progress).
pub fn render(scene: &Scene, s: &Settings, cancel: &AtomicBool, on_tile: &(dyn Fn() + Sync)) -> Image {
    use rayon::prelude::*;
    let t0 = Instant::now();
    let (w, h) = (s.width, s.height);
    let ts = s.tile.max(1);
    let mut tiles = Vec::new();
    for ty in (0..h).step_by(ts as usize) {
        for tx in (0..w).step_by(ts as usize) {
            tiles.push((tx, ty, ts.min(w - tx), ts.min(h - ty)));
        }
    }
    let aspect = w as f64 / h as f64;
    let spp = s.spp.max(1);
    let outs: Vec<Option<TileOut>> = tiles
        .par_iter()
        .map(|&(x0, y0, tw, th)| {
            if cancel.load(Ordering::Relaxed) {
                return None;
            }
            let mut counters = Counters::default();
            let mut sum = Vec::with_capacity((tw * th) as usize);
            let mut var = Vec::with_capacity((tw * th) as usize);
            for y in y0..y0 + th {
                for x in x0..x0 + tw {
                    let mut rng = Rng::for_stream(s.seed, y as u64 * w as u64 + x as u64);
                    let mut acc = Rgb::ZERO;
                    let mut s1 = 0.0;
                    let mut s2 = 0.0;
                    for _ in 0..spp {
                        let (jx, jy) = (rng.uniform(), rng.uniform());
                        let ray = scene.camera.ray((x as f64 + jx) / w as f64, (y as f64 + jy) / h as f64, aspect);
                        let v = trace(scene, ray, &mut rng, s.max_depth, &mut counters);
                        if v.is_finite() {
                            acc += v;
                            let m = v.mean();
                            s1 += m;
                            s2 += m * m;
                        } else {
                            counters.invalid_samples += 1;
                        }
                    }
                    let n = spp as f64;
                    sum.push(acc / n);
                    let mean = s1 / n;
                    var.push(if spp > 1 { ((s2 / n - mean * mean).max(0.0)) / (n - 1.0) } else { 0.0 });
                }
            }
            on_tile();
            Some(TileOut { x0, y0, w: tw, h: th, sum, var, counters })
        })
        .collect();
    let npx = (w * h) as usize;
    let mut img = Image {
        width: w,
        height: h,
        pixels: vec![Rgb::ZERO; npx],
        variance: vec![0.0; npx],
        done: vec![false; npx],
        counters: Counters::default(),
        tiles_done: 0,
        tiles_total: tiles.len() as u32,
        interrupted: false,
        render_s: 0.0,
    };
    for t in outs.into_iter().flatten() {
        img.tiles_done += 1;
        img.counters.add(&t.counters);
        for j in 0..t.h {
            for i in 0..t.w {
                let k = ((t.y0 + j) * w + t.x0 + i) as usize;
                let l = (j * t.w + i) as usize;
                img.pixels[k] = t.sum[l];
                img.variance[k] = t.var[l];
                img.done[k] = true;
            }
        }
    }
    img.interrupted = img.tiles_done < img.tiles_total;
    img.render_s = t0.elapsed().as_secs_f64();
    img
}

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
                let ray = scene.camera.ray(rng.uniform(), rng.uniform(), 1.0);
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
                    let d = uniform_sphere(rng.uniform(), rng.uniform());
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
        let ray = scene.camera.ray(rng.uniform(), rng.uniform(), 1.0);
        let mut tmax = f64::INFINITY;
        match &scene.bvh {
            crate::accel::Accel::Sah4(b) => {
                let (_, a, c) = b.closest_counted(&ray, &mut tmax, |id, tm| scene.test_prim(id, &ray, tm, &Skip::NONE));
                nv += a;
                np += c;
            }
            crate::accel::Accel::Cw(_) => {
                // obvhs does not count nodes; count primitive tests only.
                scene.bvh.closest(&ray, &mut tmax, |id, tm| {
                    np += 1;
                    scene.test_prim(id, &ray, tm, &Skip::NONE)
                });
            }
        }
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
    }
}
