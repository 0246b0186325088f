//! Render soak (issue 14, part 4): the dense built-ins rendered with every method, counting
//! NaN/Inf samples, repaired network outputs, inference errors and level decreases.
//!
//! Invariant: `invalid_samples`, `inference_errors` and `level_decreases` are 0 for every
//! scene and method, and every pixel is finite and non-negative; repairs are counted, not
//! failures (the repair rule is what keeps such hits valid). Deterministic per seed.

use renderer::accel::BvhKind;
use renderer::lod::{InferenceMode, LodOptions, LodRule, Method};
use renderer::scene::Scene;
use renderer::{render, Settings};
use std::fmt::Write as _;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// The scenes soaked by default.
pub const SCENES: [&str; 2] = ["furball-dense", "critters-dense"];

/// One rendering method of the soak.
#[derive(Clone, Copy, Debug)]
pub struct Variant {
    pub name: &'static str,
    pub method: Method,
    pub rule: LodRule,
    pub inference: InferenceMode,
}

/// Every method: reference, naive, aggregated, lod with both rules, aggregated with cached
/// inference.
pub const VARIANTS: [Variant; 6] = [
    Variant { name: "reference", method: Method::Reference, rule: LodRule::Footprint, inference: InferenceMode::Inline },
    Variant { name: "naive", method: Method::Naive, rule: LodRule::Footprint, inference: InferenceMode::Inline },
    Variant { name: "aggregated", method: Method::Aggregated, rule: LodRule::Footprint, inference: InferenceMode::Inline },
    Variant { name: "aggregated cached", method: Method::Aggregated, rule: LodRule::Footprint, inference: InferenceMode::Cached },
    Variant { name: "lod footprint", method: Method::Lod, rule: LodRule::Footprint, inference: InferenceMode::Inline },
    Variant { name: "lod bounce", method: Method::Lod, rule: LodRule::Bounce, inference: InferenceMode::Inline },
];

/// One render's counts.
#[derive(Clone, Debug, Default)]
pub struct SoakRow {
    pub scene: String,
    pub variant: String,
    pub paths: u64,
    pub bounces: u64,
    pub network_calls: u64,
    pub invalid_samples: u64,
    pub bad_pixels: u64,
    pub inference_errors: u64,
    pub repaired_range_hits: u64,
    pub repaired_energy_hits: u64,
    pub level_decreases: u64,
    pub build_s: f64,
    pub render_s: f64,
}

impl SoakRow {
    /// Failures: NaN/Inf samples or pixels, inference errors, level decreases.
    pub fn failures(&self) -> u64 {
        self.invalid_samples + self.bad_pixels + self.inference_errors + self.level_decreases
    }
}

/// Builds `scene` for `v` (group size 8 for naive/aggregated) at image height `height`.
pub fn build(scene: &str, v: &Variant, height: u32) -> anyhow::Result<Scene> {
    let l = renderer::load(scene)?;
    let lod = LodOptions { method: v.method, group_size: 8, rule: v.rule, inference: v.inference, image_height: height, ..Default::default() };
    Ok(Scene::build_lod(&l.spec, &l.name, &l.base_dir, BvhKind::default(), lod)?)
}

/// Renders `scene` with `v` at `size`² pixels and `spp` samples (seed `seed`) and counts.
pub fn soak_one(scene: &str, v: &Variant, size: u32, spp: u32, seed: u64, on_tile: &(dyn Fn() + Sync)) -> anyhow::Result<SoakRow> {
    let t0 = Instant::now();
    let sc = build(scene, v, size)?;
    let build_s = t0.elapsed().as_secs_f64();
    let s = Settings { width: size, height: size, spp, seed, ..Default::default() };
    let t1 = Instant::now();
    let img = render(&sc, &s, &AtomicBool::new(false), on_tile);
    let c = img.counters;
    Ok(SoakRow {
        scene: scene.to_string(),
        variant: v.name.to_string(),
        paths: c.paths,
        bounces: c.bounces,
        network_calls: c.network_calls,
        invalid_samples: c.invalid_samples,
        bad_pixels: img.pixels.iter().filter(|p| !(p.is_finite() && p.min_channel() >= 0.0)).count() as u64,
        inference_errors: c.inference_errors,
        repaired_range_hits: c.repaired_range_hits,
        repaired_energy_hits: c.repaired_energy_hits,
        level_decreases: c.level_decreases,
        build_s,
        render_s: t1.elapsed().as_secs_f64(),
    })
}

/// The soak table (Markdown) with a total row.
pub fn table(rows: &[SoakRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| scene | method | paths | bounces | network calls | NaN/Inf samples | bad pixels | inference errors | repaired (range) | repaired (energy) | level decreases | render s |");
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut t = SoakRow { scene: "total".into(), ..Default::default() };
    for r in rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} |",
            r.scene, r.variant, r.paths, r.bounces, r.network_calls, r.invalid_samples, r.bad_pixels, r.inference_errors,
            r.repaired_range_hits, r.repaired_energy_hits, r.level_decreases, r.render_s
        );
        t.paths += r.paths;
        t.bounces += r.bounces;
        t.network_calls += r.network_calls;
        t.invalid_samples += r.invalid_samples;
        t.bad_pixels += r.bad_pixels;
        t.inference_errors += r.inference_errors;
        t.repaired_range_hits += r.repaired_range_hits;
        t.repaired_energy_hits += r.repaired_energy_hits;
        t.level_decreases += r.level_decreases;
        t.render_s += r.render_s;
    }
    let _ = writeln!(
        s,
        "| **total** | | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} |",
        t.paths, t.bounces, t.network_calls, t.invalid_samples, t.bad_pixels, t.inference_errors, t.repaired_range_hits,
        t.repaired_energy_hits, t.level_decreases, t.render_s
    );
    s
}
