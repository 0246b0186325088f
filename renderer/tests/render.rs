//! End-to-end checks of the integrator: furnace, analytic Lambertian scenes, determinism, CLI.

use bcsdf::Rgb;
use renderer::geometry::Ray;
use renderer::{render, Image, Settings};
use renderer::scene::Scene;
use std::process::Command;
use std::sync::atomic::AtomicBool;

fn build_src(src: &str) -> Scene {
    let spec = renderer::parse(src, "test.toml").unwrap();
    Scene::build(&spec, "test", std::path::Path::new(".")).unwrap()
}

fn run(scene: &Scene, s: &Settings, threads: usize) -> Image {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| render(scene, s, &AtomicBool::new(false), &|| {}))
}

fn settings(w: u32, h: u32, spp: u32) -> Settings {
    Settings { width: w, height: h, spp, max_depth: 256, seed: 1, tile: 16, ..Default::default() }
}

/// Lossless fur on a white ball in a uniform white sky: every pixel is 1.
fn check_furnace(src: &str, spp: u32) {
    let scene = build_src(src);
    let img = run(&scene, &settings(32, 32, spp), 2);
    assert_eq!(img.counters.invalid_samples, 0);
    let mean = renderer::mean_radiance(&img);
    for c in mean {
        assert!((c - 1.0).abs() < 0.01, "furnace mean {mean:?}");
    }
    // A pixel's own variance estimate is unreliable at a few samples (the estimator is close to
    // discrete), so its noise is taken as the larger of its own and the median pixel's.
    let mut vars: Vec<f64> = img.variance.iter().copied().filter(|v| *v > 0.0).collect();
    vars.sort_by(f64::total_cmp);
    let typical = vars.get(vars.len() / 2).copied().unwrap_or(0.0).sqrt();
    let mut worst = 0.0f64;
    for (p, v) in img.pixels.iter().zip(&img.variance) {
        let sigma = v.sqrt().max(typical);
        for c in p.0 {
            let dev = (c - 1.0).abs();
            worst = worst.max(dev / (sigma + 1e-9));
            assert!(dev <= 5.0 * sigma + 1e-9, "pixel {c} off by {:.1} sigma ({sigma}); {:?}", dev / sigma, img.counters);
        }
    }
    // Cut paths would darken the image: with max_depth 256 there must be (almost) none.
    assert!(img.counters.depth_limited_paths * 1000 <= img.counters.paths, "{:?}", img.counters);
    eprintln!("furnace mean {mean:?}, worst deviation {worst:.2} sigma, {:.1} bounces/path", img.counters.bounces as f64 / img.counters.paths as f64);
}

#[test]
fn furnace_lossless_fur_is_white() {
    let src = renderer::builtins::builtin("furnace").unwrap();
    check_furnace(&src, 16);
}

#[test]
fn furnace_with_medulla_free_lossless_fur() {
    // Another lossless fiber (no medulla) in much denser fur (≈ 10 bounces per path): still 1.
    let src = renderer::builtins::builtin("furnace")
        .unwrap()
        .replace("count = 6000", "count = 20000")
        .replace("preset = \"lossless\"", "preset = \"lossless\"\n[fur.fiber]\nkappa = 0.0");
    check_furnace(&src, 8);
}

#[test]
fn absorbing_fur_never_exceeds_the_furnace() {
    let src = renderer::builtins::builtin("furnace").unwrap().replace("preset = \"lossless\"", "preset = \"light\"");
    let scene = build_src(&src);
    let img = run(&scene, &settings(24, 24, 8), 2);
    for (p, v) in img.pixels.iter().zip(&img.variance) {
        for c in p.0 {
            assert!(c <= 1.0 + 6.0 * v.sqrt() + 0.02, "pixel {c} above the furnace");
        }
    }
}

#[test]
fn lambertian_ball_in_uniform_sky_is_albedo_times_sky() {
    let src = renderer::builtins::builtin("lambert").unwrap();
    let scene = build_src(&src);
    let (w, h) = (32, 32);
    let img = run(&scene, &settings(w, h, 32), 2);
    let sphere = scene.surfaces().spheres[0];
    let expect_in = Rgb::new(0.4, 1.0, 1.6);
    let expect_out = Rgb::splat(2.0);
    let (mut n_in, mut n_out) = (0, 0);
    let mut sum_in = Rgb::ZERO;
    for y in 0..h {
        for x in 0..w {
            // Classify the pixel by its four corners (the silhouette is convex).
            let hits = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
                .iter()
                .filter(|(dx, dy)| {
                    let r: Ray = scene.camera().ray((x as f64 + dx) / w as f64, (y as f64 + dy) / h as f64, 1.0);
                    sphere.intersect(&r, 0.0, f64::INFINITY).is_some()
                })
                .count();
            let k = (y * w + x) as usize;
            let p = img.pixels[k];
            let sigma = img.variance[k].sqrt();
            if hits == 4 {
                n_in += 1;
                sum_in += p;
                for c in 0..3 {
                    assert!((p.0[c] - expect_in.0[c]).abs() <= 6.0 * sigma * expect_in.0[c] + 0.05, "({x},{y}) {p:?}");
                }
            } else if hits == 0 {
                n_out += 1;
                assert_eq!(p, expect_out, "sky pixel ({x},{y})");
            }
        }
    }
    assert!(n_in > 200 && n_out > 200, "{n_in} {n_out}");
    let mean = sum_in / n_in as f64;
    for c in 0..3 {
        assert!((mean.0[c] / expect_in.0[c] - 1.0).abs() < 0.01, "mean {mean:?} vs {expect_in:?}");
    }
}

#[test]
fn lambertian_plane_under_a_directional_light_is_exact() {
    // L = albedo/π · E · cos θ = 0.6/π · π · cos 60° = 0.3, noise free (delta light, no sky).
    let src = r#"
[camera]
from = [0, 2, 0.5]
to = [0, 0, 0]
fov = 30
[[directional]]
direction = [0.8660254037844386, 0.5, 0]
irradiance = 3.141592653589793
[[plane]]
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = 0.6
"#;
    let scene = build_src(src);
    let img = run(&scene, &settings(16, 16, 2), 2);
    for p in &img.pixels {
        for c in p.0 {
            assert!((c - 0.3).abs() < 1e-9, "{c}");
        }
    }
}

#[test]
fn sphere_light_over_a_plane_matches_the_analytic_irradiance() {
    // A point directly below a sphere light of radius r at height d sees E = π L (r/d)²; the
    // Lambertian floor then has radiance albedo · L · (r/d)². Look straight down at that point.
    let src = r#"
[camera]
from = [0, 0.5, 0]
to = [0, 0, 0]
up = [0, 0, 1]
fov = 0.5
[[sphere_light]]
center = [0, 1, 0]
radius = 0.25
radiance = 8
[[plane]]
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = 0.5
"#;
    let scene = build_src(src);
    let img = run(&scene, &settings(4, 4, 256), 2);
    let expect = 0.5 * 8.0 * 0.0625;
    let mean = renderer::mean_radiance(&img);
    for c in mean {
        assert!((c / expect - 1.0).abs() < 0.01, "{mean:?} vs {expect}");
    }
}

#[test]
fn images_do_not_depend_on_thread_count_or_tiles() {
    let scene = renderer::build("furball").unwrap();
    let s = settings(40, 40, 2);
    let a = run(&scene, &s, 1);
    let b = run(&scene, &s, 2);
    let c = run(&scene, &Settings { tile: 7, ..s.clone() }, 3);
    assert_eq!(a.pixels, b.pixels);
    assert_eq!(a.pixels, c.pixels);
    assert_eq!(a.counters, b.counters);
    // The scene (strand growth and BVH build run on the pool too) built on other thread counts
    // renders the same image.
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let other = pool.install(|| renderer::build("furball").unwrap());
        assert_eq!(other.strands().segments.len(), scene.strands().segments.len());
        assert_eq!(run(&other, &s, 2).pixels, a.pixels, "scene built on {threads} threads");
    }
    // A different seed gives a different image.
    let d = run(&scene, &Settings { seed: 2, ..s }, 2);
    assert_ne!(a.pixels, d.pixels);
}

#[test]
fn cancelled_render_returns_a_valid_partial_image() {
    let scene = renderer::build("lambert").unwrap();
    let img = render(&scene, &settings(32, 32, 1), &AtomicBool::new(true), &|| {});
    assert!(img.interrupted);
    assert_eq!(img.tiles_done, 0);
    assert_eq!(img.pixels.len(), 32 * 32);
    assert!(img.pixels.iter().all(|p| p.is_finite()));
}

/// Strands a `[[fur]]` asset of a built-in grows (given as a count, or as a density over a
/// named sphere or finite plane).
fn planned_strands(spec: &renderer::SceneSpec, f: &renderer::spec::FurSpec) -> u64 {
    f.count.on_area(spec.growth_area(f).expect("built-ins grow fur on spheres and finite planes")) as u64
}

/// Built-ins in the paper's regime: millions of real-radius strands (built by the bench, not here).
const PAPER_REGIME: [&str; 3] = ["hamsters", "hamsters-dark", "pelt-dense"];

#[test]
fn every_builtin_parses_and_small_ones_build() {
    for name in renderer::builtins::BUILTIN_NAMES {
        let l = renderer::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let segs: u64 = l.spec.fur.iter().map(|f| planned_strands(&l.spec, f) * f.segments as u64).sum::<u64>()
            + l.spec.block.iter().map(|b| b.count as u64 * b.segments as u64).sum::<u64>();
        if name.ends_with("-large") || PAPER_REGIME.contains(&name) {
            // Large variants and the paper's regime reach millions of segments.
            assert!(segs >= 1_900_000, "{name}: {segs} segments");
        } else {
            let s = Scene::build(&l.spec, name, &l.base_dir).unwrap();
            assert!(!s.lights().lights().is_empty());
            assert_eq!(s.strands().segments.len() as u64, segs, "{name}");
        }
    }
    // The paper's regime: fibers of real radius (10–40 µm), clumped, ≥ 1 M strands for hamsters.
    for name in PAPER_REGIME {
        let l = renderer::load(name).unwrap();
        assert!(l.spec.fur.iter().all(|f| (10e-6..=40e-6).contains(&f.radius) && f.clump.is_some()), "{name}");
        assert!(l.spec.fur.iter().flat_map(|f| &f.guard).all(|g| (10e-6..=40e-6 + 1e-12).contains(&g.radius)), "{name}");
    }
    let hamsters: u64 = { let l = renderer::load("hamsters").unwrap(); l.spec.fur.iter().map(|f| planned_strands(&l.spec, f)).sum() };
    assert!(hamsters >= 1_000_000, "{hamsters}");
    // Dense variants: 10× the strands of the base scene at the same fiber radius.
    for base in ["furball", "critters"] {
        let strands = |n: &str| -> (u64, Vec<f64>) {
            let l = renderer::load(n).unwrap();
            (l.spec.fur.iter().map(|f| planned_strands(&l.spec, f)).sum(), l.spec.fur.iter().map(|f| f.radius).collect())
        };
        let ((a, ra), (b, rb)) = (strands(base), strands(&format!("{base}-dense")));
        // Per-critter counts are rounded from the ball's area: allow that rounding (≤ 5 per asset).
        assert!(b.abs_diff(10 * a) <= 5 * ra.len() as u64, "{base}-dense: {b} strands vs 10 × {a}");
        assert_eq!(rb, ra, "{base}-dense");
    }
}

#[test]
fn fur_reference_errors_name_the_field() {
    let src = renderer::builtins::builtin("furnace").unwrap().replace("on = \"ball\"", "on = \"bal\"");
    let spec = renderer::parse(&src, "t.toml").unwrap();
    let e = Scene::build(&spec, "t", std::path::Path::new(".")).unwrap_err();
    assert_eq!(e.to_string(), "field `fur[0].on`: no surface named `bal` (named surfaces: ball)");
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_renderer"))
}

#[test]
fn cli_renders_and_writes_all_outputs() {
    let dir = std::env::temp_dir().join(format!("furlod-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stem = dir.join("lam");
    let out = bin()
        .args(["render", "lambert", "--width", "16", "--height", "12", "--spp", "2", "--threads", "2", "-q", "-o"])
        .arg(&stem)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for ext in ["png", "exr", "json"] {
        assert!(stem.with_extension(ext).exists(), "{ext}");
    }
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(stem.with_extension("json")).unwrap()).unwrap();
    assert_eq!(stats["samples"], 16 * 12 * 2);
    assert_eq!(stats["width"], 16);
    assert!(stats["rays_traced"].as_u64().unwrap() >= 384);
    // Compare an image with itself.
    let exr = stem.with_extension("exr");
    let out = bin().args(["compare", "--json", "--diff"]).arg(dir.join("d.png")).arg(&exr).arg(&exr).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["rel_mse"], 0.0);
    assert!(dir.join("d.png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_reports_bad_scenes_with_field_and_line() {
    let dir = std::env::temp_dir().join(format!("furlod-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.toml");
    std::fs::write(&f, "[camera]\nfrom = [0, 0, 1]\nto = [0, 0, 0]\nfov = -5\n[environment]\nradiance = 1\n").unwrap();
    let out = bin().arg("render").arg(&f).arg("-q").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml:4:7: field `camera.fov`: must be in (0, 180) degrees, got -5"), "{err}");
    let out = bin().args(["render", "no-such-scene", "-q"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is neither a scene file nor a built-in scene"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fur_grows_on_an_obj_mesh_and_rays_leaving_fibers_do_not_self_intersect() {
    let dir = std::env::temp_dir().join(format!("furlod-obj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A unit cube (quads, fanned into 12 triangles).
    std::fs::write(
        dir.join("cube.obj"),
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
         f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n",
    )
    .unwrap();
    let toml = r#"
[camera]
from = [0.5, 1.5, 3]
to = [0, 0, 0]
fov = 40
[environment]
radiance = 1
[[mesh]]
name = "box"
obj = "cube.obj"
scale = 0.5
translate = [-0.25, -0.25, -0.25]
albedo = 1
[[fur]]
on = "box"
count = 400
segments = 4
length = 0.2
radius = 0.004
preset = "lossless"
"#;
    std::fs::write(dir.join("s.toml"), toml).unwrap();
    let l = renderer::load(dir.join("s.toml").to_str().unwrap()).unwrap();
    let scene = Scene::build(&l.spec, "s", &l.base_dir).unwrap();
    assert_eq!(scene.surfaces().triangles.len(), 12);
    assert_eq!(scene.strands().segments.len(), 1600);
    // Strands start on the cube and are no longer than 0.2.
    for s in &scene.strands().segments {
        assert!(s.p0.iter().chain(s.p1.iter()).all(|c| c.abs() <= 0.25 + 0.2 + 1e-5), "{s:?}");
    }
    // Rays leaving a fiber hit point, in any direction, never hit that fiber again at t ≈ 0.
    let mut rng = bcsdf::sampling::Rng::new(9);
    let mut checked = 0;
    for _ in 0..4000 {
        let ray = scene.camera().ray(rng.uniform(), rng.uniform(), 1.0);
        let Some(h) = scene.intersect(&ray, &renderer::scene::Skip::NONE) else { continue };
        let renderer::scene::HitKind::Fiber { strand, radius } = h.kind else { continue };
        assert!((-1.0..=1.0).contains(&h.h));
        let skip = renderer::scene::Skip { prim: h.prim, strand, strand_t: 4.0 * radius as f64 };
        for _ in 0..8 {
            let d = bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform());
            if let Some(h2) = scene.intersect(&Ray::new(h.p, d), &skip) {
                assert!(h2.prim != h.prim);
                assert!(h2.t > 1e-7, "self-intersection at t = {}", h2.t);
            }
            checked += 1;
        }
    }
    assert!(checked > 500, "{checked}");
    // Furnace: lossless fur on a white cube renders 1.
    let img = run(&scene, &settings(24, 24, 8), 2);
    let mean = renderer::mean_radiance(&img);
    assert!((mean[0] - 1.0).abs() < 0.01, "{mean:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn lambertian_plane_under_a_gradient_sky() {
    // L(ω) = B + (T − B)(1 + cos θ)/2 over the upper hemisphere; a plane of albedo a reflects
    // a · (B + (T − B) · (1 + 2/3) / 2) = a · (B + 5/6 (T − B)).
    let src = r#"
[camera]
from = [0, 2, 0.5]
to = [0, 0, 0]
fov = 20
[environment]
top = [1.2, 0.6, 2.4]
bottom = [0.0, 0.6, 1.2]
[[plane]]
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = 0.5
"#;
    let scene = build_src(src);
    let img = run(&scene, &settings(16, 16, 64), 2);
    let mean = renderer::mean_radiance(&img);
    let expect = [0.5 * (5.0 / 6.0) * 1.2, 0.5 * 0.6, 0.5 * (1.2 + 5.0 / 6.0 * 1.2)];
    for c in 0..3 {
        assert!((mean[c] / expect[c] - 1.0).abs() < 0.01, "{mean:?} vs {expect:?}");
    }
}

#[cfg(unix)]
#[test]
fn cli_ctrl_c_writes_a_valid_partial_image() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let dir = std::env::temp_dir().join(format!("furlod-int-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stem = dir.join("int");
    // Long enough (minutes) that the interrupt always lands mid-render.
    let mut child = bin()
        .args(["render", "furball", "--spp", "4096", "--width", "64", "--height", "64", "--tile", "8", "--threads", "2", "-o"])
        .arg(&stem)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The summary line after the scene build means the Ctrl-C handler is installed.
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "renderer exited early");
        if line.contains("BVH") {
            break;
        }
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let st = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(st.success());
    let mut rest = String::new();
    let _ = std::io::Read::read_to_string(&mut err, &mut rest);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{rest}");
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(stem.with_extension("json")).unwrap()).unwrap();
    assert_eq!(stats["interrupted"], true);
    assert!(stats["tiles_done"].as_u64().unwrap() < 64);
    let (w, h, px) = renderer::output::read_exr(&stem.with_extension("exr")).unwrap();
    assert_eq!((w, h), (64, 64));
    assert!(px.iter().all(|p| p.is_finite()));
    assert!(stem.with_extension("png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn two_lights_add_up() {
    // Plane of albedo a under a directional light (E = π at 60°) and a uniform sky L:
    // a · (E cos θ / π + L) = 0.6 · (0.5 + 0.25) = 0.45. Light selection is non-uniform here.
    let src = r#"
[camera]
from = [0, 2, 0.5]
to = [0, 0, 0]
fov = 20
[environment]
radiance = 0.25
[[directional]]
direction = [0.8660254037844386, 0.5, 0]
irradiance = 3.141592653589793
[[plane]]
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = 0.6
"#;
    let scene = build_src(src);
    assert!(((0..scene.lights().lights().len()).map(|i| scene.lights().prob(i)).sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(scene.lights().prob(0) != scene.lights().prob(1));
    let img = run(&scene, &settings(16, 16, 64), 2);
    let mean = renderer::mean_radiance(&img);
    for c in mean {
        assert!((c / 0.45 - 1.0).abs() < 0.01, "{mean:?}");
    }
}

/// Dense fur: 20 µm fibers packed so that a fiber's neighbours are within 0.1 mm. Secondary
/// rays leave fiber surfaces (as the integrator spawns them: from the hit point, skipping the
/// fiber itself) in random directions; every BVH must return the closest hit an exact brute
/// force over all segments finds. (`obvhs` 0.4.0 clamped the box entry distance to 1e-4 and
/// missed boxes a ray leaves within 0.1 mm of its origin; `vendor/obvhs/PATCHED.md`.)
#[test]
fn secondary_rays_in_dense_fur_find_the_closest_hit_of_a_brute_force() {
    use renderer::accel::BvhKind;
    use renderer::scene::{HitKind, Skip};
    let src = r#"
[camera]
from = [0.0, 0.0, 0.004]
to = [0.0, 0.0, 0.0]
fov = 40
[environment]
radiance = 1
[[block]]
center = [0, 0, 0]
axis = [1, 0, 0]
length = 0.004
width = 0.002
height = 0.002
count = 3000
radius = 0.00001
segments = 4
seed = 5
preset = "light"
"#;
    let spec = renderer::parse(src, "dense.toml").unwrap();
    let scenes: Vec<Scene> = [BvhKind::Obvhs, BvhKind::Sah4]
        .into_iter()
        .map(|k| Scene::build_with(&spec, "dense", std::path::Path::new("."), k).unwrap())
        .collect();
    let reference = &scenes[0];
    let segments = &reference.strands().segments;
    let brute = |ray: &Ray, skip: &Skip| -> Option<(u32, f64)> {
        let mut best: Option<(u32, f64)> = None;
        for id in 0..segments.len() as u32 {
            let tmax = best.map_or(f64::INFINITY, |b| b.1);
            if let Some(t) = reference.test_prim(id, ray, tmax, skip).filter(|&t| t < tmax) {
                best = Some((id, t));
            }
        }
        best
    };
    let mut rng = bcsdf::sampling::Rng::new(17);
    let (mut rays, mut near) = (0, 0);
    let mut wrong = [0usize; 2];
    while rays < 600 {
        let cam = reference.camera().ray(0.3 + 0.4 * rng.uniform(), 0.3 + 0.4 * rng.uniform(), 1.0);
        let Some(h) = reference.intersect(&cam, &Skip::NONE) else { continue };
        let HitKind::Fiber { .. } = h.kind else { continue };
        // Primitive ids differ between the BVHs (leaf order): skip the fiber by its strand.
        let skip = Skip { prim: renderer::scene::NO_PRIM, ..reference.fiber_skip(&h) };
        let ray = Ray::new(h.p, bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform()));
        rays += 1;
        let truth = brute(&ray, &skip);
        near += truth.is_some_and(|(_, t)| t < 1e-4) as usize;
        for (k, s) in scenes.iter().enumerate() {
            // Segment ids are in each BVH's own leaf order: compare distances.
            let got = s.intersect(&ray, &skip).map(|g| g.t);
            if got.map(|t| (t * 1e9).round()) != truth.map(|(_, t)| (t * 1e9).round()) {
                wrong[k] += 1;
            }
        }
    }
    assert!(near > 100, "the scene must be dense: only {near} of {rays} closest hits within 0.1 mm");
    assert_eq!(wrong, [0, 0], "rays with another closest hit than the brute force, per BVH (obvhs, sah4)");
}
