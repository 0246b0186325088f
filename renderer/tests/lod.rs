//! Aggregated geometry and the `naive` / `aggregated` methods.

use renderer::accel::BvhKind;
use renderer::lod::{InferenceMode, LodOptions, LodRule, Method, LEVEL_GROUP_SIZES};
use renderer::{render, Image, Settings};
use renderer::scene::Scene;
use std::sync::atomic::AtomicBool;

fn build(name: &str, method: Method, k: u32) -> Scene {
    let src = renderer::builtins::builtin(name).unwrap();
    let spec = renderer::parse(&src, name).unwrap();
    Scene::build_lod(&spec, name, std::path::Path::new("."), BvhKind::default(), LodOptions { method, group_size: k, ..Default::default() }).unwrap()
}

fn run(scene: &Scene, s: &Settings, threads: usize) -> Image {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| render(scene, s, &AtomicBool::new(false), &|| {}))
}

#[test]
fn aggregated_scenes_account_for_every_strand() {
    let reference = build("furball", Method::Reference, 8);
    for k in [1, 8, 64] {
        let s = build("furball", Method::Naive, k);
        assert_eq!(s.source_strands(), reference.strand_count());
        assert_eq!(s.strands().strand_n.len() as u64, s.strand_count());
        assert_eq!(s.strands().strand_n.iter().map(|&n| n as u64).sum::<u64>(), reference.strand_count(), "K = {k}");
        assert_eq!(s.strand_count(), reference.strand_count().div_ceil(k as u64));
        assert_eq!(s.strands().seg_rho.len(), s.strands().segments.len());
        // Aggregated strands are at least as thick as the thickest fiber they replace at the
        // root (all strands of an asset share root radius and taper).
        let r_ref = reference.strands().segments.iter().map(|g| g.r0.max(g.r1)).fold(0.0f32, f32::max);
        let r_root_min = s.strands().segments.iter().map(|g| g.r0.max(g.r1)).fold(f32::INFINITY, f32::min);
        if k > 1 {
            assert!(r_root_min >= r_ref * 0.3 * 0.999, "K = {k}: {r_root_min} < tip of {r_ref}");
        }
    }
    assert!(build("furball", Method::Aggregated, 1).strands().segments.len() == reference.strands().segments.len());
}

#[test]
fn bad_group_sizes_are_named_errors() {
    let src = renderer::builtins::builtin("furball").unwrap();
    let spec = renderer::parse(&src, "furball").unwrap();
    let e = Scene::build_lod(&spec, "f", std::path::Path::new("."), BvhKind::default(), LodOptions { method: Method::Naive, group_size: 0, ..Default::default() })
        .unwrap_err();
    assert_eq!(e.to_string(), "--group-size must be in [1, 1000] (the network's N domain), got 0");
}

#[test]
fn aggregated_method_renders_finite_deterministic_images() {
    let scene = build("furball", Method::Aggregated, 8);
    let s = Settings { width: 24, height: 24, spp: 2, max_depth: 64, seed: 3, tile: 8, ..Default::default() };
    let a = run(&scene, &s, 1);
    let b = run(&scene, &Settings { tile: 5, ..s.clone() }, 2);
    assert_eq!(a.counters.invalid_samples, 0);
    assert_eq!(a.counters.inference_errors, 0);
    assert!(a.counters.network_calls > 0, "{:?}", a.counters);
    // Direct transport is taken as null collisions: some hits on aggregates pass straight through.
    assert!(a.counters.pass_throughs > 0, "{:?}", a.counters);
    for p in &a.pixels {
        assert!(p.is_finite() && p.0.iter().all(|&c| c >= 0.0), "{p:?}");
    }
    assert_eq!(a.pixels, b.pixels);
    assert_eq!(a.counters, b.counters);
}

// The aggregated white furnace (1 ± 2%) is an end-to-end test: tests/tests/furnace.rs.

/// Diagnostics (run with `--ignored --nocapture`): the network's energies for the built-in
/// presets against the single fiber's albedo.
#[test]
#[ignore]
fn probe_network_energies() {
    use bcsdf::aggregated::{direct_transmission, AggregatedBcsdf};
    use bcsdf::{FiberParams, FurBcsdf, Vec3};
    for (k, v) in inference::default_model().metadata() {
        eprintln!("model {k}: {}", v.chars().take(200).collect::<String>());
    }
    for name in ["red-fox", "lossless", "dark"] {
        let p = FiberParams::preset(name).unwrap();
        for (n, rho) in [(8.0, 0.6), (8.0, 0.2), (8.0, 0.05), (64.0, 0.3), (64.0, 0.05)] {
            for theta in [0.0f64, 0.6] {
                let wo = Vec3::new(theta.sin(), theta.cos(), 0.0);
                let o = inference::default_model().predict_rgb(&p, rho, n, theta).unwrap();
                let a_d = direct_transmission(n, rho);
                let agg = AggregatedBcsdf::new(FurBcsdf::new(p), rho, n, a_d);
                let f = agg.prepare(wo, &o);
                let single = FurBcsdf::new(p).prepare(wo).albedo();
                eprintln!(
                    "{name} N={n} rho={rho} th={theta}: single {:?}  raw u {:.3} At {:.3} Am {:.3} Ab {:.3} (green)  A_d {a_d:.3}  repaired albedo {:?} {:?}",
                    single.0, o[1].u, o[1].a_t, o[1].a_m, o[1].a_b, f.albedo().0, f.repairs()
                );
            }
        }
    }
    for k in [8, 64] {
        let sc = build("furball", Method::Aggregated, k);
        let mut h = [0usize; 6];
        for &r in &sc.strands().seg_rho {
            h[(((r - 0.05) / 0.1) as usize).min(5)] += 1;
        }
        let at_min = sc.strands().seg_rho.iter().filter(|&&r| r <= 0.0501).count();
        eprintln!("furball K={k}: rho histogram (0.05-wide bins of 0.1 from 0.05) {h:?}, at the 0.05 floor {at_min} of {}", sc.strands().seg_rho.len());
    }
}

#[test]
fn cli_methods_and_named_errors() {
    let dir = std::env::temp_dir().join(format!("furlod-lod-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stem = dir.join("agg");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_renderer"))
        .args(["render", "furball", "--width", "8", "--height", "8", "--spp", "1", "--method", "aggregated", "--group-size", "64", "-q", "-o"])
        .arg(&stem)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(stem.with_extension("json")).unwrap()).unwrap();
    assert_eq!(json["method"], "aggregated");
    assert_eq!(json["group_size"], 64);
    assert_eq!(json["source_strands"], 3000);
    assert_eq!(json["strands"], 47);
    // The command line's default inference is the cached tables (one per material and N).
    assert_eq!(json["inference"], "cached");
    assert!(json["inference_tables"].as_u64().unwrap() > 0, "{}", json["inference_tables"]);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_renderer"))
        .args(["render", "furball", "--method", "naive", "--group-size", "5000", "-q", "-o"])
        .arg(&stem)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&out.stderr).trim(), "error: --group-size must be in [1, 1000] (the network's N domain), got 5000");
    std::fs::remove_dir_all(&dir).ok();
}

fn build_opts(name: &str, lod: LodOptions) -> Scene {
    let src = renderer::builtins::builtin(name).unwrap();
    let spec = renderer::parse(&src, name).unwrap();
    Scene::build_lod(&spec, name, std::path::Path::new("."), BvhKind::default(), lod).unwrap()
}

fn lod(rule: LodRule, height: u32, build_all: bool) -> LodOptions {
    LodOptions { method: Method::Lod, rule, image_height: height, build_all_levels: build_all, ..Default::default() }
}

#[test]
fn every_level_of_the_hierarchy_covers_every_strand() {
    let scene = build_opts("critters", lod(LodRule::Bounce, 32, true));
    assert_eq!(scene.levels().assets.len(), scene.fur().len());
    for (a, asset) in scene.levels().assets.iter().zip(scene.fur()) {
        let grown = a.rank.len() as u64;
        // The Morton ranks are a permutation of the strands.
        let mut r = a.rank.clone();
        r.sort_unstable();
        assert!(r.iter().enumerate().all(|(i, &x)| i as u32 == x));
        for (lev, &k) in a.levels.iter().zip(&LEVEL_GROUP_SIZES) {
            assert!(lev.built, "build_all_levels builds K = {k}");
            assert_eq!(lev.k, k);
            assert_eq!(lev.strands as u64, grown.div_ceil(k as u64));
            let n: u64 = (lev.first_strand..lev.first_strand + lev.strands).map(|s| scene.strands().strand_n[s as usize] as u64).sum();
            assert_eq!(n, grown, "K = {k}: every grown strand is in exactly one aggregate");
            assert!(lev.first_strand >= asset.first_strand && lev.first_strand + lev.strands <= asset.first_strand + asset.strands);
        }
        // Coarser levels are wider.
        assert!(a.widths.windows(2).all(|w| w[0] < w[1]), "{:?}", a.widths);
    }
    assert_eq!(scene.strands().seg_rho.len(), scene.strands().segments.len());
}

#[test]
fn unselectable_levels_are_not_built_and_pruning_does_not_change_the_image() {
    // At 32 pixels the footprint rule can select only level 0 on furball; the bounce rule adds K = 64.
    let s = Settings { width: 32, height: 32, spp: 2, max_depth: 32, seed: 5, tile: 8, ..Default::default() };
    for rule in [LodRule::Footprint, LodRule::Bounce] {
        let pruned = build_opts("furball", lod(rule, 32, false));
        let all = build_opts("furball", lod(rule, 32, true));
        let built: Vec<bool> = pruned.levels().assets[0].levels.iter().map(|l| l.built).collect();
        let report = pruned.levels().report();
        assert_eq!(report.iter().map(|l| l.built).collect::<Vec<_>>(), built);
        assert!(report.iter().all(|l| l.built == (l.segments > 0)));
        match rule {
            LodRule::Footprint => assert_eq!(built, [true, false, false, false]),
            LodRule::Bounce => assert_eq!(built, [true, false, true, false]),
        }
        let a = run(&pruned, &s, 2);
        let b = run(&all, &s, 2);
        assert_eq!(a.pixels, b.pixels, "{rule:?}");
        assert_eq!(a.counters.level_hits, b.counters.level_hits);
    }
    // At 8 pixels no ray's footprint is under the K = 8 width: level 0 itself is not built.
    let s = Settings { width: 8, height: 8, spp: 4, max_depth: 32, seed: 5, tile: 8, ..Default::default() };
    let pruned = build_opts("furball", lod(LodRule::Footprint, 8, false));
    let all = build_opts("furball", lod(LodRule::Footprint, 8, true));
    assert!(!pruned.levels().assets[0].levels[0].built);
    assert!(pruned.strands().segments.len() < all.strands().segments.len() / 4);
    let (a, b) = (run(&pruned, &s, 2), run(&all, &s, 2));
    assert_eq!(a.pixels, b.pixels);
    assert_eq!(a.counters.level_hits[0], 0);
    // A ray that would choose a pruned level (no camera path: footprint 0) still meets the fur,
    // at a built level.
    let bounce = build_opts("furball", lod(LodRule::Bounce, 32, false));
    let levels = &bounce.levels().assets[0];
    assert_eq!(levels.built_for, vec![0, 2, 2, 2]);
    let cone = renderer::lod::ConeState { path_len: 0.0, floor: 1 };
    let mut rng = bcsdf::sampling::Rng::new(8);
    let mut fiber_hits = 0;
    for _ in 0..2000 {
        let ray = bounce.camera().ray(rng.uniform(), rng.uniform(), 1.0);
        let hit = bounce.intersect_cone(&ray, &renderer::scene::Skip::NONE, cone);
        if let Some(hit) = hit.filter(|h| matches!(h.kind, renderer::scene::HitKind::Fiber { .. })) {
            assert_eq!(hit.level, 2, "{hit:?}");
            fiber_hits += 1;
        }
    }
    assert!(fiber_hits > 100, "{fiber_hits}");
}

#[test]
fn lod_paths_never_go_finer_and_renders_are_deterministic_across_threads() {
    // At 24 pixels camera rays choose level 0 or 1, later rays level 2 or 3.
    let opts = lod(LodRule::Bounce, 24, false);
    let scene = build_opts("critters", opts);
    let s = Settings { width: 24, height: 24, spp: 2, max_depth: 64, seed: 3, tile: 8, ..Default::default() };
    let a = run(&scene, &s, 1);
    let b = run(&scene, &Settings { tile: 5, ..s.clone() }, 2);
    assert_eq!(a.pixels, b.pixels);
    assert_eq!(a.counters, b.counters);
    assert_eq!(a.counters.level_decreases, 0);
    assert_eq!(a.counters.invalid_samples, 0);
    assert_eq!(a.counters.inference_errors, 0);
    assert!(a.counters.level_hits.iter().filter(|&&h| h > 0).count() >= 2, "{:?}", a.counters.level_hits);
    assert!(a.counters.network_calls > 0);
    for p in &a.pixels {
        assert!(p.is_finite() && p.0.iter().all(|&c| c >= 0.0), "{p:?}");
    }
}

#[test]
fn cached_inference_is_close_to_inline() {
    let inline = build_opts("furball", LodOptions { method: Method::Aggregated, group_size: 8, ..Default::default() });
    let cached = build_opts("furball", LodOptions { method: Method::Aggregated, group_size: 8, inference: InferenceMode::Cached, ..Default::default() });
    assert!(inline.network().tables().is_empty());
    assert!(!cached.network().tables().is_empty());
    let s = Settings { width: 24, height: 24, spp: 4, max_depth: 64, seed: 2, tile: 8, ..Default::default() };
    let a = run(&inline, &s, 2);
    let b = run(&cached, &s, 2);
    assert_eq!(a.counters.table_lookups, 0);
    assert!(b.counters.table_lookups > 0 && b.counters.table_lookups == b.counters.network_calls, "{:?}", b.counters);
    let m = renderer::output::metrics(&b.pixels, &a.pixels);
    assert!(m.rel_mse.is_finite() && m.rel_mse < 0.05, "{m:?}");
}

/// `--inference table:FILE` with a fit table that holds the network's own outputs at the cached
/// tables' nodes renders exactly what `cached` renders (same values, same interpolation), and a
/// table that lacks the scene's pairs is refused with exactly those pairs as the request.
#[test]
fn a_fit_table_of_the_networks_outputs_renders_like_cached() {
    use bcsdf::fit_table::{fiber_to_array, rho_node, theta_node, FitTable, TableEntry};
    use renderer::network::{RHO_NODES, THETA_NODES};
    let opts = LodOptions { method: Method::Aggregated, group_size: 8, ..Default::default() };
    let cached = build_opts("furball", LodOptions { inference: InferenceMode::Cached, ..opts });
    let mut table_scene = build_opts("furball", opts);
    let mut table = FitTable::empty(RHO_NODES, THETA_NODES);
    let request = table_scene.set_fit_table(&table).unwrap_err();
    assert!(!request.entries.is_empty());
    let model = inference::default_model();
    for e in &request.entries {
        let fiber = bcsdf::fit_table::fiber_from_array(&e.fiber).unwrap();
        let outputs = (0..RHO_NODES * THETA_NODES)
            .map(|k| model.predict_rgb(&fiber, rho_node(k / THETA_NODES, RHO_NODES), e.n as f64, theta_node(k % THETA_NODES, THETA_NODES)).unwrap().map(|o| o.to_array()))
            .collect();
        assert_eq!(e.fiber, fiber_to_array(&fiber).to_vec());
        table.entries.push(TableEntry { fiber: e.fiber.clone(), n: e.n, outputs, fit_error: vec![[0.0; 3]; RHO_NODES * THETA_NODES], borrowed: vec![] });
    }
    table_scene.set_fit_table(&table).unwrap();
    assert_eq!(table_scene.network().mode(), InferenceMode::Table);
    assert_eq!(table_scene.network().tables().len(), cached.network().tables().len());
    let s = Settings { width: 16, height: 16, spp: 2, max_depth: 32, seed: 3, tile: 8, ..Default::default() };
    let a = run(&cached, &s, 2);
    let b = run(&table_scene, &s, 2);
    assert!(b.counters.table_lookups > 0);
    assert_eq!(a.pixels, b.pixels);
}

/// Prints the largest difference between the cached tables and inline inference over random
/// (ρ, θ_i), per output, for the `red-fox` fiber (README, "Cached inference").
/// `cargo test -p renderer --release --test lod cache_probe -- --ignored --nocapture`
#[test]
#[ignore]
fn cache_probe() {
    use bcsdf::aggregated::{OUTPUT_NAMES, RHO_DOMAIN};
    let model = inference::default_model();
    let fiber = bcsdf::FiberParams::preset("red-fox").unwrap();
    let mats = vec![renderer::material::Material::Fur(Box::new(bcsdf::FurBcsdf::new(fiber)))];
    for n in [8u32, 64, 512] {
        let t = renderer::network::Tables::build(model, &mats, [(0, n)]).unwrap();
        let mut worst = [0f64; 15];
        let mut rng = bcsdf::sampling::Rng::new(11);
        let samples = 20_000;
        for _ in 0..samples {
            let rho = (RHO_DOMAIN.0.ln() + (RHO_DOMAIN.1.ln() - RHO_DOMAIN.0.ln()) * rng.uniform()).exp();
            let theta = (rng.uniform() - 0.5) * std::f64::consts::PI;
            let exact = model.predict_rgb(&fiber, rho, n as f64, theta).unwrap();
            let got = t.lookup(0, n, rho, theta).unwrap();
            for c in 0..3 {
                for (k, (a, b)) in exact[c].to_array().iter().zip(got[c].to_array()).enumerate() {
                    worst[k] = worst[k].max((a - b).abs());
                }
            }
        }
        // At ρ = 0.05 (a table node, where furball's aggregates sit) only θ_i is interpolated.
        let mut worst_floor = 0f64;
        for _ in 0..samples {
            let theta = (rng.uniform() - 0.5) * std::f64::consts::PI;
            let exact = model.predict_rgb(&fiber, RHO_DOMAIN.0, n as f64, theta).unwrap();
            let got = t.lookup(0, n, RHO_DOMAIN.0, theta).unwrap();
            for c in 0..3 {
                for (a, b) in exact[c].to_array().iter().zip(got[c].to_array()) {
                    worst_floor = worst_floor.max((a - b).abs());
                }
            }
        }
        let list: Vec<String> = OUTPUT_NAMES.iter().zip(worst).map(|(n, w)| format!("{n} {w:.2e}")).collect();
        eprintln!("N = {n}: {} bytes, max |cached − inline| over {samples} random (ρ, θ_i): {}; at ρ = 0.05: {worst_floor:.2e}", t.bytes(), list.join(", "));
    }
}

/// Prints the cost of one fiber vertex (prepare, one NEE evaluation, one sample) of the
/// `red-fox` fiber with its medulla (κ = 0.86), with κ = 10⁻⁴ and with κ = 0, where the BCSDF
/// skips the medulla lobes (README, "Skips").
/// `cargo test -p renderer --release --test lod medulla_probe -- --ignored --nocapture`
#[test]
#[ignore]
fn medulla_probe() {
    let base = bcsdf::FiberParams::preset("red-fox").unwrap();
    let n = 200_000;
    for kappa in [0.86, 1e-4, 0.0] {
        let f = bcsdf::FurBcsdf::new(bcsdf::FiberParams { kappa, ..base });
        let mut rng = bcsdf::sampling::Rng::new(1);
        let mut sink = 0.0;
        let t = std::time::Instant::now();
        for _ in 0..n {
            let wo = bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform());
            let wi = bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform());
            let fr = f.prepare(wo);
            let (e, pdf) = fr.eval_pdf(wi);
            sink += e.mean() + pdf;
            if let Some(s) = fr.sample(rng.uniform4()) {
                sink += s.pdf;
            }
        }
        let us = t.elapsed().as_secs_f64() / n as f64 * 1e6;
        eprintln!("κ = {kappa}: {us:.2} µs per vertex (prepare + eval_pdf + sample), has_medulla = {} ({sink:.1})", bcsdf::FiberParams { kappa, ..base }.has_medulla());
    }
}

/// A ray meeting an aggregated strand from outside makes a full crossing; one that starts on its
/// axis and leaves makes part of one (the partial-crossing rule of `renderer::lod`).
#[test]
fn rays_leaving_an_aggregate_they_start_in_make_partial_crossings() {
    use renderer::geometry::Ray;
    use renderer::scene::{Crossing, HitKind, Line, Skip};
    // Eight strands: one aggregate at K = 8, nothing overlapping it.
    let src = renderer::builtins::builtin("furball").unwrap().replace("count = 3000", "count = 8");
    let spec = renderer::parse(&src, "one-aggregate").unwrap();
    let lod = |method| LodOptions { method, group_size: 8, ..Default::default() };
    let s = Scene::build_lod(&spec, "one-aggregate", std::path::Path::new("."), BvhKind::default(), lod(Method::Aggregated)).unwrap();
    assert_eq!(s.strand_count(), 1);
    let id = s.strands().segments.len() / 2;
    let seg = s.strands().segments[id];
    let v = |p: [f32; 3]| bcsdf::Vec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let (p0, p1) = (v(seg.p0), v(seg.p1));
    let mid = (p0 + p1) * 0.5;
    let axis = (p1 - p0).normalized();
    let side = axis.orthonormal_basis().0;
    let radius = 0.5 * (seg.r0 + seg.r1) as f64;
    let chord = 0.5 * std::f64::consts::PI * radius;
    let (n, rho) = s.aggregate_of(s.strands().seg_strand[id], id as u32);
    let a_d = bcsdf::aggregated::direct_transmission(n as f64, rho);
    assert!(a_d > 0.05 && a_d < 0.95, "A_d = {a_d}");
    let on_line = |ray: Ray| {
        let line = Line { ray, skip: Skip::NONE };
        let h = s.intersect(&ray, &Skip::NONE).unwrap();
        let c = s.crossing_at(&line, &h, h.t);
        (h, line, c)
    };
    // From outside, aimed at the axis: an entering hit, a full crossing; the far wall of the
    // same line passes (the entry's A_d was for the chord).
    let (h, line, c) = on_line(Ray::new(mid + side * (3.0 * radius), -side));
    assert!(matches!(h.kind, HitKind::Fiber { .. }) && h.prim == id as u32, "{h:?}");
    assert_eq!(c, Crossing::Pass(a_d));
    let roots = seg.intersect_both(&line.ray, 0.0, f64::INFINITY);
    let far_t = roots[1].expect("the far wall").t;
    assert!((far_t - h.t - 2.0 * radius).abs() < 0.1 * radius, "far wall {} after the entry for R = {radius}", far_t - h.t);
    let far = renderer::scene::Hit { t: far_t - h.t, p: line.ray.at(far_t), ..h };
    // (Inside another segment where the aggregate's segments are shorter than they are fat.)
    let c = s.crossing_at(&line, &far, far_t);
    assert!(matches!(c, Crossing::Pass(1.0) | Crossing::Inside), "{c:?}");
    // Whatever wall of the strand the continued line meets next (this segment's far wall
    // skipped, as after a pass-through) also passes: the line entered the strand from outside.
    let next_wall = s.intersect(&Ray::new(h.p, -side), &Skip { prim: h.prim, ..Skip::NONE }).unwrap();
    let c = s.crossing_at(&line, &next_wall, h.t + next_wall.t);
    assert!(matches!(c, Crossing::Pass(1.0) | Crossing::Inside), "{c:?}");
    // The line's origin on the aggregate's wall (a vertex there): the aggregate itself is skipped.
    let vertex = Line { ray: Ray::new(h.p, -side), skip: s.fiber_skip(&h) };
    assert_eq!(s.crossing_at(&vertex, &far, far.t), Crossing::Skipped);
    assert_eq!(s.crossing_at(&vertex, &next_wall, next_wall.t), Crossing::Skipped);
    // From the axis outward: it leaves after about one radius, 2/π of the mean chord, with A_d^c.
    let (h, _, c) = on_line(Ray::new(mid, side));
    assert!(h.prim == id as u32, "{h:?}");
    assert!((h.t - radius).abs() < 0.05 * radius, "t = {} for R = {radius}", h.t);
    let Crossing::Partial { a_d: pa, radius: pr, along } = c else { panic!("{c:?}") };
    assert_eq!(pa, a_d);
    let p = Crossing::partial_pass(pa, pr, along, h.t, 0.0);
    let partial = p.ln() / a_d.ln();
    // Measured from the line's previous stop: half-way out, half the crossing is left.
    let half = Crossing::partial_pass(pa, pr, along, h.t, 0.5 * h.t).ln() / a_d.ln();
    assert!((half - 0.5 * partial).abs() < 1e-9, "{half} against {partial}");
    assert!((partial - h.t / chord).abs() < 1e-6 && partial > 0.5 && partial < 0.7, "{partial}");
    // The strand's links survive the BVH's reordering: the middle of the next segment's axis is
    // inside the strand near this segment, this segment's own middle only when it counts itself,
    // a point three radii off the axis in neither case.
    let no = renderer::strands::NO_LINK;
    let (next, back) = match s.strands().seg_next[id] {
        l if l != no => (l, &s.strands().seg_prev),
        _ => (s.strands().seg_prev[id], &s.strands().seg_next),
    };
    assert_ne!(next, no);
    let g = s.strands().segments[next as usize];
    assert_eq!(back[next as usize], id as u32);
    assert_eq!(s.strands().seg_strand[next as usize], s.strands().seg_strand[id]);
    assert!(s.strands().inside_near(id, (v(g.p0) + v(g.p1)) * 0.5, true));
    assert!(!s.strands().inside_near(id, mid, true) && s.strands().inside_near(id, mid, false));
    assert!(!s.strands().inside_near(id, mid + side * (3.0 * radius), false));
    // So does each segment's stored A_d: that of its own strand's N and its own ρ.
    for (i, &strand) in s.strands().seg_strand.iter().enumerate() {
        let (n, rho) = s.aggregate_of(strand, i as u32);
        assert_eq!(s.direct_of(i as u32), if n > 1 { bcsdf::aggregated::direct_transmission(n as f64, rho) } else { 0.0 }, "segment {i}");
    }
    // The eight strands themselves (reference): single fibers stop a line, even one that starts
    // inside one.
    let r = Scene::build_lod(&spec, "one-aggregate", std::path::Path::new("."), BvhKind::default(), lod(Method::Reference)).unwrap();
    for g in &r.strands().segments {
        let c = (v(g.p0) + v(g.p1)) * 0.5;
        let out = (v(g.p1) - v(g.p0)).normalized().orthonormal_basis().0;
        let ray = Ray::new(c, out);
        let h = r.intersect(&ray, &Skip::NONE).unwrap();
        assert_eq!(r.crossing_at(&Line { ray, skip: Skip::NONE }, &h, h.t), Crossing::Opaque);
    }
}

/// The product of the pass probabilities of every wall a ray meets before `tmax` (0 at an opaque
/// hit): what the shadow-ray walk, which decides them in traversal order, must average to.
fn exact_transmittance(scene: &Scene, ray: &renderer::geometry::Ray, tmax: f64, skip: &renderer::scene::Skip) -> f64 {
    let (walls, opaque_at) = ordered_walls(scene, ray, skip);
    if opaque_at < tmax { 0.0 } else { walls.iter().filter(|&&(t, _)| t < tmax).map(|&(_, p)| p).product() }
}

#[test]
fn shadow_transmittance_estimates_are_unbiased() {
    // Delta tracking returns 0 or 1; over many streams its mean is the exact product.
    use bcsdf::sampling::{Rng, uniform_sphere};
    use renderer::geometry::Ray;
    use renderer::lod::ConeState;
    use renderer::scene::Skip;
    let scene = build("furball-dense", Method::Aggregated, 8);
    let mut rng = Rng::new(31);
    let (mut tested, mut several) = (0, 0);
    while tested < 40 {
        let cam = scene.camera().ray(rng.uniform(), rng.uniform(), 1.0);
        let Some(h) = scene.intersect(&cam, &Skip::NONE) else { continue };
        let ray = Ray::new(h.p, uniform_sphere(rng.uniform(), rng.uniform()));
        let skip = scene.fiber_skip(&h);
        let exact = exact_transmittance(&scene, &ray, f64::INFINITY, &skip);
        if !(exact > 0.0 && exact < 1.0) {
            continue;
        }
        tested += 1;
        several += (exact < 0.3) as usize;
        let n = 4000;
        let mean = (0..n)
            .map(|i| renderer::integrator::transmittance(&scene, &ray, f64::INFINITY, &skip, ConeState::default(), &mut Rng::for_stream(5, i)))
            .inspect(|&t| assert!(t == 0.0 || t == 1.0, "estimate {t}"))
            .sum::<f64>()
            / n as f64;
        let sd = (exact * (1.0 - exact) / n as f64).sqrt();
        assert!((mean - exact).abs() < 4.5 * sd + 1e-3, "ray {tested}: mean {mean} vs exact {exact} (sd {sd})");
    }
    assert!(several > 3, "only {several} rays cross enough fur to test the product");
}

/// The walls of a line in order, with their pass probabilities (those below 1), up to its first
/// opaque hit, and that hit's distance (infinity for none, or an emitting sphere): the ordered
/// steps, wall by wall, that the one-traversal queries must agree with.
fn ordered_walls(scene: &Scene, ray: &renderer::geometry::Ray, skip: &renderer::scene::Skip) -> (Vec<(f64, f64)>, f64) {
    use renderer::scene::{Crossing, HitKind, Line, Skip};
    let line = Line { ray: *ray, skip: *skip };
    let (mut walls, mut travelled, mut last_stop, mut r, mut sk) = (Vec::new(), 0.0, 0.0, *ray, *skip);
    loop {
        let Some(h) = scene.intersect(&r, &sk) else { return (walls, f64::INFINITY) };
        let t = travelled + h.t;
        match h.kind {
            HitKind::Light(_) => return (walls, f64::INFINITY),
            HitKind::Surface => return (walls, t),
            HitKind::Fiber { .. } => {}
        }
        match scene.crossing_at(&line, &h, t) {
            Crossing::Opaque => return (walls, t),
            Crossing::Pass(p) => {
                if p < 1.0 {
                    walls.push((t, p));
                }
                last_stop = t;
            }
            Crossing::Partial { a_d, radius, along } => {
                walls.push((t, Crossing::partial_pass(a_d, radius, along, t, last_stop)));
                last_stop = t;
            }
            Crossing::Skipped | Crossing::Inside => {}
        }
        travelled = t;
        sk = Skip { prim: h.prim, ..Skip::NONE };
        r = renderer::geometry::Ray::new(h.p, r.d);
    }
}

#[test]
fn a_line_query_stops_where_ordered_null_collisions_would() {
    // One traversal with every wall's trial decided inside it: the hit falls on wall k with
    // probability p_1 ⋯ p_{k−1} (1 − p_k), as for trials made in order, wall by wall.
    use bcsdf::sampling::{uniform_sphere, Rng};
    use renderer::geometry::Ray;
    use renderer::lod::ConeState;
    use renderer::scene::{Line, LineStops};
    let scene = build("furball-dense", Method::Aggregated, 8);
    let mut rng = Rng::new(41);
    let (mut tested, mut deep) = (0, 0);
    while tested < 30 {
        // Lines from points inside the fur (inside aggregates, so with partial crossings too),
        // leaving from no fiber (a line's skip is tested with the partial crossings above).
        let o = bcsdf::Vec3::new(rng.uniform() - 0.5, rng.uniform(), rng.uniform() - 0.5) * 0.12;
        let ray = Ray::new(o, uniform_sphere(rng.uniform(), rng.uniform()));
        let skip = renderer::scene::Skip::NONE;
        let (walls, _) = ordered_walls(&scene, &ray, &skip);
        if walls.len() < 2 {
            continue;
        }
        tested += 1;
        deep += (walls.len() >= 4) as usize;
        let n = 4000;
        let mut at = vec![0usize; walls.len() + 1];
        for i in 0..n {
            let mut stops = LineStops::new(Rng::for_stream(9, i).next_u64());
            let hit = scene.intersect_line(&Line { ray, skip }, ConeState::default(), &mut stops);
            let passed = stops.passed;
            let t = hit.map_or(f64::INFINITY, |h| h.t);
            // Which wall stopped it (the last slot: none of them).
            let k = walls.iter().position(|&(tw, _)| (tw - t).abs() <= 1e-9 * (1.0 + tw)).unwrap_or(walls.len());
            at[k] += 1;
            let (all, free) = passed.before(t);
            assert_eq!((all - free) as usize, walls.iter().filter(|&&(tw, _)| tw < t * (1.0 - 1e-12)).count(), "ray {tested}: walls passed by trial");
        }
        let mut reach = 1.0;
        for (k, &(_, p)) in walls.iter().enumerate().chain([(walls.len(), &(0.0, 0.0))]) {
            let want = reach * (1.0 - p);
            let got = at[k] as f64 / n as f64;
            let sd = (want * (1.0 - want) / n as f64).sqrt();
            assert!((got - want).abs() < 4.5 * sd + 1e-3, "ray {tested}, wall {k}: {got} against {want} (sd {sd})");
            reach *= p;
        }
    }
    assert!(deep > 3, "only {deep} lines cross enough walls");
}

/// Per-pixel and whole-image agreement of two renders of one scene within their noise: the
/// largest pixel z-score (each pixel's noise floored at the median pixel's, a few-sample variance
/// being unreliable) and the z-score of the mean radiance.
fn agreement(a: &Image, b: &Image) -> (f64, f64) {
    let var = |img: &Image| {
        let mut v: Vec<f64> = img.variance.iter().copied().filter(|v| *v > 0.0).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let floor = var(a) + var(b);
    let mut worst = 0.0f64;
    let (mut diff, mut total_var) = (0.0, 0.0);
    for ((pa, pb), (va, vb)) in a.pixels.iter().zip(&b.pixels).zip(a.variance.iter().zip(&b.variance)) {
        let v = (va + vb).max(floor);
        for (ca, cb) in pa.0.iter().zip(pb.0) {
            worst = worst.max((ca - cb).abs() / v.sqrt());
            diff += ca - cb;
            total_var += va + vb;
        }
    }
    (worst, diff.abs() / total_var.sqrt())
}

#[test]
fn one_walk_shadow_rays_render_like_the_closest_hit_steps() {
    use renderer::integrator::MeasureSwitches;
    // Deep aggregated fur (shadow rays cross several aggregates) and lod levels.
    for (name, scene) in [("furball-dense aggregated", build("furball-dense", Method::Aggregated, 8)), ("critters lod", build_opts("critters", lod(LodRule::Bounce, 20, false)))] {
        let s = Settings { width: 20, height: 20, spp: 16, max_depth: 64, seed: 5, tile: 8, ..Default::default() };
        let walk = run(&scene, &s, 2);
        let stepped = run(&scene, &Settings { seed: 6, measure: MeasureSwitches { shadow_stepped: true, ..Default::default() }, ..s.clone() }, 2);
        assert!(walk.counters.shadow_rays > 1000, "{name}: {:?}", walk.counters);
        assert_eq!(walk.counters.invalid_samples + stepped.counters.invalid_samples, 0);
        let (worst, mean_z) = agreement(&walk, &stepped);
        eprintln!("{name}: worst pixel {worst:.2} sigma, mean radiance {mean_z:.2} sigma apart");
        assert!(worst < 5.5 && mean_z < 4.0, "{name}: worst pixel {worst:.2} sigma, mean {mean_z:.2} sigma");
    }
}
