//! `renderer` command line: render, compare, bench-bvh, show.

// `!(x > 0.0)` is deliberate throughout: it is true for NaN as well; index loops over the three
// axes / four BVH lanes read clearer than zipped iterators.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop, clippy::collapsible_if)]

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use renderer::accel::BvhKind;
use renderer::lod::{InferenceMode, LodOptions, LodRule, Method};
use renderer::output::{self, ToneMap};
use renderer::integrator::MeasureSwitches;
use renderer::{render, Scene, Settings, Stats};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(name = "renderer", version, about = "Reference path tracer for fur (furlod)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Render a scene (a TOML file or a built-in name) to PNG + EXR + JSON statistics.
    Render(RenderArgs),
    /// Compare two EXR images: relMSE, MSE, PSNR and a false-colour difference PNG.
    Compare(CompareArgs),
    /// Measure BVH build time, memory and traversal speed on a scene.
    BenchBvh(BvhBenchArgs),
    /// Run time against error of every method: ground truth (cached), each method at a series
    /// of spp; writes bench.csv, bench.svg, summary.json, index.html and PNGs.
    Bench(MethodBenchArgs),
    /// Print a built-in scene's TOML (a documented example of the scene format).
    Show {
        /// Built-in scene name.
        name: String,
    },
}

#[derive(clap::Args, Debug)]
struct RenderArgs {
    /// Scene: path to a .toml file, or a built-in (furball, pelt, block, critters, each also
    /// as NAME-large; furball-dense, critters-dense; the paper-regime hamsters, hamsters-dark,
    /// pelt-dense; furnace, lambert).
    scene: String,
    /// Image width in pixels [default: scene's, else 256].
    #[arg(long)]
    width: Option<u32>,
    /// Image height in pixels [default: scene's, else 256].
    #[arg(long)]
    height: Option<u32>,
    /// Samples per pixel [default: scene's, else 16].
    #[arg(long)]
    spp: Option<u32>,
    /// Maximum number of scattering events per path [default: scene's, else 256].
    #[arg(long)]
    max_depth: Option<u32>,
    /// Random seed [default: scene's, else 0].
    #[arg(long)]
    seed: Option<u64>,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Output path stem: writes STEM.png, STEM.exr and STEM.json [default: the scene name].
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Exposure in stops for the PNG (linear × 2^exposure) [default: scene's, else 0].
    #[arg(long, allow_hyphen_values = true)]
    exposure: Option<f64>,
    /// Tone mapping for the PNG.
    #[arg(long, value_enum, default_value_t = ToneMap::Aces)]
    tonemap: ToneMap,
    /// Tile edge in pixels.
    #[arg(long, default_value_t = 16)]
    tile: u32,
    /// BVH builder.
    #[arg(long, value_enum, default_value_t = BvhKind::Obvhs)]
    bvh: BvhKind,
    /// How fur is rendered: every strand (reference), aggregated strands with the single-fiber
    /// BCSDF (naive) or with the aggregated BCSDF from the network (aggregated).
    #[arg(long, value_enum, default_value_t = Method::Reference)]
    method: Method,
    /// Strands per aggregated strand (K) for naive and aggregated, 1..=1000.
    #[arg(long, default_value_t = 8)]
    group_size: u32,
    /// `lod`: level choice per ray (footprint, or footprint plus a K = 64 floor after the
    /// first bounce).
    #[arg(long, value_enum, default_value_t = LodRule::default())]
    lod_rule: LodRule,
    /// `lod`: a level is fine enough while its strand width ≤ this × the ray footprint.
    #[arg(long, default_value_t = renderer::lod::DEFAULT_FRACTION, allow_hyphen_values = true)]
    lod_fraction: f64,
    /// `lod`, rule bounce: K of the floor level after the first bounce (8, 64 or 512).
    #[arg(long, default_value_t = renderer::lod::BOUNCE_LEVEL_K)]
    lod_bounce_k: u32,
    /// `lod`: also build the levels no ray can select (to measure what pruning saves).
    #[arg(long, hide = true)]
    lod_build_all: bool,
    /// Network evaluation at aggregated hits: `cached` (tables over ρ and θ_i per material and
    /// N, interpolated; the default: its error is far under the model's bias), `inline` (one
    /// network call per hit), or `table:FILE`: no network, fits of simulated bundles from FILE
    /// (the oracle; a missing FILE or missing pairs write FILE's request and say how to fill it).
    #[arg(long, default_value = "cached", value_parser = parse_inference)]
    inference: InferenceArg,
    /// Network weights (.safetensors from `trainer export`) for `aggregated` [default: the model
    /// embedded in the `inference` crate].
    #[arg(long)]
    model: Option<PathBuf>,
    /// Measurement only: call the network also on aggregated-method strands with N = 1 (what
    /// skipping it saves; README of the renderer crate, "Skips").
    #[arg(long, hide_short_help = true)]
    measure_network_at_n1: bool,
    /// Measurement only: shadow rays find the closest hit and build its hit record instead of an
    /// any-hit query (what skipping shading work on shadow rays saves).
    #[arg(long, hide_short_help = true)]
    measure_shadow_closest: bool,
    /// Measurement only: shadow rays through aggregates step from crossing to crossing with one
    /// closest-hit query each instead of one any-hit walk (what the walk saves).
    #[arg(long, hide_short_help = true)]
    measure_shadow_stepped: bool,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(clap::Args, Debug)]
struct CompareArgs {
    /// Test image (EXR).
    a: PathBuf,
    /// Reference image (EXR); relMSE divides by its squared value.
    b: PathBuf,
    /// Write the false-colour per-pixel relative squared error here.
    #[arg(long)]
    diff: Option<PathBuf>,
    /// Error that maps to white in the difference image [default: the 99th percentile].
    #[arg(long)]
    scale: Option<f64>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
struct MethodBenchArgs {
    /// Scene (file or built-in).
    scene: String,
    /// Image width in pixels.
    #[arg(long, default_value_t = 128)]
    width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 128)]
    height: u32,
    /// Samples per pixel of the method renders, ascending.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    spp: Vec<u32>,
    /// Samples per pixel of the ground truth (reference method), even: rendered as two
    /// independent halves of GT_SPP/2 spp whose difference measures its noise.
    #[arg(long, default_value_t = 256)]
    gt_spp: u32,
    /// Seed of the ground truth's first half (the second's is derived from it).
    #[arg(long, default_value_t = 0)]
    gt_seed: u64,
    /// Seed of the method renders (must differ from the ground truth's seeds).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Maximum scattering events per path.
    #[arg(long, default_value_t = 256)]
    max_depth: u32,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// Methods to run, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "reference,naive,aggregated,lod-footprint,lod-bounce")]
    methods: Vec<renderer::bench::BenchMethod>,
    /// K of naive and aggregated, 1..=1000.
    #[arg(long, default_value_t = 8)]
    group_size: u32,
    /// Footprint fraction f of the lod methods.
    #[arg(long, default_value_t = renderer::lod::DEFAULT_FRACTION, allow_hyphen_values = true)]
    lod_fraction: f64,
    /// K of the lod-bounce floor level after the first bounce (8, 64 or 512).
    #[arg(long, default_value_t = renderer::lod::BOUNCE_LEVEL_K)]
    lod_bounce_k: u32,
    /// Network evaluation at aggregated hits (as for `render`: cached, inline or table:FILE;
    /// cached by default).
    #[arg(long, default_value = "cached", value_parser = parse_inference)]
    inference: InferenceArg,
    /// Output folder: the report, its keyed ground truth (ground-truth.exr, its halves and
    /// ground-truth.json, reused by a later run with the same settings) and the render cache
    /// `cache/` [default: bench/SCENE].
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// No progress bar or per-render lines.
    #[arg(short, long)]
    quiet: bool,
    /// Re-render everything, the ground truth included, ignoring the renders cached by an
    /// earlier (e.g. interrupted) run of the same command.
    #[arg(long)]
    fresh: bool,
}

#[derive(clap::Args, Debug)]
struct BvhBenchArgs {
    /// Scene (file or built-in).
    #[arg(default_value = "furball-large")]
    scene: String,
    /// Number of rays per measurement.
    #[arg(long, default_value_t = 1_000_000)]
    rays: usize,
    /// Worker threads [default: all cores].
    #[arg(long)]
    threads: Option<usize>,
    /// BVH builder.
    #[arg(long, value_enum, default_value_t = BvhKind::Obvhs)]
    bvh: BvhKind,
    /// Geometry to trace: `reference` (every strand), or the aggregated strands of `naive` /
    /// `aggregated` (the same geometry for both), to compare primitive tests per ray.
    #[arg(long, value_enum, default_value_t = Method::Reference)]
    method: Method,
    /// Strands per aggregate for `naive` / `aggregated`.
    #[arg(long, default_value_t = 8)]
    group_size: u32,
}

/// Writes to stdout; a closed pipe (`renderer compare … | head -1`) is not an error.
fn emit(text: &str) -> Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => r.context("cannot write to stdout"),
    }
}

static CANCEL: AtomicBool = AtomicBool::new(false);

/// First Ctrl-C: sets `CANCEL` and says what happens next (`first`); a second one exits with
/// status 130 saying `second`.
fn on_ctrl_c(first: &'static str, second: &'static str) -> Result<()> {
    ctrlc::set_handler(move || {
        if CANCEL.swap(true, Ordering::SeqCst) {
            eprintln!("\ninterrupted twice: {second}");
            std::process::exit(130);
        }
        eprintln!("\ninterrupt: {first} (Ctrl-C again to abort)");
    })
    .context("cannot install the Ctrl-C handler")
}

fn main() {
    let cli = Cli::parse();
    let code = match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    };
    std::process::exit(code);
}

/// Most worker threads `--threads` accepts: rayon starts every thread up front, so an absurd
/// count would spend minutes (or the process's limits) spawning threads before any work.
const MAX_THREADS: usize = 1024;

fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        if t == 0 || t > MAX_THREADS {
            bail!("--threads must be in [1, {MAX_THREADS}], got {t}");
        }
        b = b.num_threads(t);
    }
    b.build().context("cannot start the thread pool")
}

fn run(cli: Cli) -> Result<i32> {
    match cli.cmd {
        Cmd::Render(a) => cmd_render(a),
        Cmd::Compare(a) => cmd_compare(a),
        Cmd::BenchBvh(a) => cmd_bench(a),
        Cmd::Bench(a) => cmd_method_bench(a),
        Cmd::Show { name } => match renderer::builtins::builtin(&name) {
            Some(t) => {
                emit(&t)?;
                Ok(0)
            }
            None => bail!("no built-in scene `{name}`; built-ins: {}", renderer::builtins::BUILTIN_NAMES.join(", ")),
        },
    }
}

fn cmd_render(a: RenderArgs) -> Result<i32> {
    let t_wall = Instant::now();
    let loaded = renderer::load(&a.scene)?;
    let r = &loaded.spec.render;
    let s = Settings {
        width: a.width.or(r.width.map(|c| c.0)).unwrap_or(256),
        height: a.height.or(r.height.map(|c| c.0)).unwrap_or(256),
        spp: a.spp.or(r.spp.map(|c| c.0)).unwrap_or(16),
        max_depth: a.max_depth.or(r.max_depth.map(|c| c.0)).unwrap_or(256),
        seed: a.seed.or(r.seed).unwrap_or(0),
        tile: a.tile,
        measure: MeasureSwitches { network_at_n1: a.measure_network_at_n1, shadow_closest: a.measure_shadow_closest, shadow_stepped: a.measure_shadow_stepped },
    };
    let exposure = a.exposure.or(r.exposure.map(|e| e.0)).unwrap_or(0.0);
    if s.width == 0 || s.height == 0 || s.width > 32768 || s.height > 32768 {
        bail!("--width and --height must be in [1, 32768], got {}x{}", s.width, s.height);
    }
    if s.spp == 0 {
        bail!("--spp must be at least 1");
    }
    if s.tile == 0 {
        bail!("--tile must be at least 1");
    }
    if !exposure.is_finite() {
        bail!("--exposure must be finite");
    }
    let stem = a.output.clone().unwrap_or_else(|| PathBuf::from(&loaded.name));
    let pool = pool(a.threads)?;
    let threads = pool.current_num_threads();
    on_ctrl_c("finishing the tiles in flight, then writing the partial image", "exiting without writing")?;

    let t_build = Instant::now();
    let lod = LodOptions {
        method: a.method,
        group_size: a.group_size,
        rule: a.lod_rule,
        fraction: a.lod_fraction,
        image_height: s.height,
        build_all_levels: a.lod_build_all,
        bounce_k: a.lod_bounce_k,
        // A fit table replaces the network after the build: nothing to tabulate before.
        inference: if a.inference.table.is_some() { InferenceMode::Inline } else { a.inference.mode },
    };
    lod.validate()?;
    let model: Option<Arc<inference::Mlp>> = match &a.model {
        Some(p) => Some(Arc::from(inference::Mlp::load(p).with_context(|| format!("--model {}", p.display()))?)),
        None => None,
    };
    let mut scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, a.bvh, lod))?;
    if let Some(m) = &model {
        pool.install(|| scene.set_model(m.clone()))?;
    }
    if let Some(t) = &a.inference.table {
        let table = renderer::network::read_fit_table(t)?;
        scene.set_fit_table(&table).map_err(|req| renderer::network::missing_fits(t, &req))?;
    }
    let model_info = a.method.uses_network().then(|| renderer::ModelInfo::of(scene.network().model(), a.model.as_deref()));
    if let Some(mi) = &model_info {
        if let Some(w) = mi.fiber_model_warning().filter(|_| !a.quiet) {
            eprintln!("{w}");
        }
        if mi.placeholder && !a.quiet {
            eprintln!("warning: the network ({}) is a placeholder trained on synthetic data; its outputs carry no physical meaning", mi.path);
        }
    }
    let scene_build_s = t_build.elapsed().as_secs_f64();
    if !a.quiet {
        eprintln!(
            "{} ({:?}): {} strands ({} grown in {:.2} s), {} segments, {} triangles; BVH {} nodes, {:.1} MiB, built in {:.3} s; scene built in {:.2} s",
            loaded.name,
            a.method,
            scene.strand_count(),
            scene.source_strands(),
            scene.timings().groom_s,
            scene.strands().segments.len(),
            scene.surfaces().triangles.len(),
            scene.bvh().node_count(),
            scene.bvh().bytes() as f64 / (1 << 20) as f64,
            scene.timings().bvh_s,
            scene_build_s
        );
    }
    if !a.quiet && a.method == Method::Lod {
        let levels: Vec<String> = scene
            .levels()
            .report()
            .iter()
            .map(|l| {
                let state = if l.built { format!("{} segments", l.segments) } else { "not selectable, not built".to_string() };
                format!("asset {} K = {} (width {:.3} mm): {state}", l.asset, l.k, l.width * 1e3)
            })
            .collect();
        eprintln!("LoD levels ({:?} rule, f = {}): {}", a.lod_rule, a.lod_fraction, levels.join("; "));
    }
    let tiles = s.width.div_ceil(s.tile) as u64 * s.height.div_ceil(s.tile) as u64;
    let pb = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(tiles) };
    pb.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} tiles, ETA {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let img = pool.install(|| render(&scene, &s, &CANCEL, &|| pb.inc(1)));
    pb.finish_and_clear();

    let png = stem.with_extension("png");
    let exr = stem.with_extension("exr");
    let json = stem.with_extension("json");
    output::write_exr(&exr, img.width, img.height, &img.pixels)?;
    output::write_png(&png, img.width, img.height, &img.pixels, exposure, a.tonemap)?;
    let c = img.counters;
    let rays = c.rays();
    let stats = Stats {
        scene: loaded.name.clone(),
        width: s.width,
        height: s.height,
        spp: s.spp,
        max_depth: s.max_depth,
        seed: s.seed,
        threads,
        exposure,
        tonemap: a.tonemap,
        wall_s: t_wall.elapsed().as_secs_f64(),
        scene_build_s,
        bvh: a.bvh,
        bvh_build_s: scene.timings().bvh_s,
        render_s: img.render_s,
        samples: c.paths,
        rays_traced: rays,
        rays_per_s: if img.render_s > 0.0 { rays as f64 / img.render_s } else { 0.0 },
        average_bounces_per_path: if c.paths > 0 { c.bounces as f64 / c.paths as f64 } else { 0.0 },
        fur_bounces_per_path: c.fur_bounces_per_path(),
        depth_limited_paths: c.depth_limited_paths,
        method: a.method,
        group_size: matches!(a.method, Method::Naive | Method::Aggregated).then_some(a.group_size),
        lod_rule: (a.method == Method::Lod).then_some(a.lod_rule),
        lod_fraction: (a.method == Method::Lod).then_some(a.lod_fraction),
        lod_levels: (a.method == Method::Lod).then(|| scene.levels().report()),
        inference: scene.network().mode(),
        inference_tables: scene.network().tables().len(),
        inference_table_bytes: scene.network().tables().bytes() as u64,
        inference_table_build_s: scene.network().tables().build_s,
        strands: scene.strand_count(),
        source_strands: scene.source_strands(),
        lod_build_s: scene.timings().lod_s,
        groom_s: scene.timings().groom_s,
        model: model_info,
        segments: scene.strands().segments.len() as u64,
        triangles: scene.surfaces().triangles.len() as u64,
        spheres: scene.surfaces().spheres.len() as u64,
        bvh_nodes: scene.bvh().node_count() as u64,
        bvh_bytes: scene.bvh().bytes() as u64,
        geometry_bytes: scene.geometry_bytes() as u64,
        bytes_per_segment: (!scene.strands().segments.is_empty()).then(|| scene.geometry_bytes() as f64 / scene.strands().segments.len() as f64),
        interrupted: img.interrupted,
        tiles_done: img.tiles_done,
        tiles_total: img.tiles_total,
        counters: c,
        mean_radiance: renderer::mean_radiance(&img),
    };
    let text = serde_json::to_string_pretty(&stats)? + "\n";
    output::write_atomic(&json, |tmp| std::fs::write(tmp, &text).with_context(|| format!("cannot write {}", json.display())))?;
    if !a.quiet {
        eprintln!(
            "{} spp in {:.2} s: {:.2} Mrays/s, {:.1} bounces/path ({:.1} where fur is seen); wrote {}, {}, {}",
            s.spp,
            img.render_s,
            stats.rays_per_s / 1e6,
            stats.average_bounces_per_path,
            stats.fur_bounces_per_path,
            png.display(),
            exr.display(),
            json.display()
        );
    }
    if img.interrupted {
        eprintln!("interrupted: {}/{} tiles rendered (the rest are black)", img.tiles_done, img.tiles_total);
        return Ok(130);
    }
    Ok(0)
}

fn cmd_compare(a: CompareArgs) -> Result<i32> {
    let (wa, ha, pa) = output::read_exr(&a.a)?;
    let (wb, hb, pb) = output::read_exr(&a.b)?;
    if (wa, ha) != (wb, hb) {
        bail!("image sizes differ: {} is {wa}x{ha}, {} is {wb}x{hb}", a.a.display(), a.b.display());
    }
    if let Some(s) = a.scale {
        if !(s > 0.0 && s.is_finite()) {
            bail!("--scale must be a finite number > 0, got {s}");
        }
    }
    let m = output::metrics(&pa, &pb);
    let err = output::rel_error_map(&pa, &pb);
    // Mean radiance per channel: a bias shows as a ratio away from 1 that noise does not explain.
    let mean = |p: &[bcsdf::Rgb]| -> [f64; 3] { std::array::from_fn(|c| p.iter().map(|x| x.0[c]).sum::<f64>() / p.len().max(1) as f64) };
    let (mean_a, mean_b) = (mean(&pa), mean(&pb));
    let scale = a.scale.unwrap_or_else(|| {
        let mut v = err.clone();
        v.sort_by(f64::total_cmp);
        let p = v[((v.len() as f64 * 0.99) as usize).min(v.len() - 1)];
        if p > 0.0 { p } else { 1e-6 }
    });
    if let Some(d) = &a.diff {
        output::write_error_png(d, wa, ha, &err, scale)?;
    }
    if a.json {
        let v = serde_json::json!({
            "rel_mse": m.rel_mse, "mse": m.mse,
            "psnr_db": if m.psnr_db.is_finite() { Some(m.psnr_db) } else { None },
            "rel_mse_eps": m.rel_mse_eps, "diff_scale": scale,
            "diff": a.diff.as_ref().map(|p| p.display().to_string()),
            "mean_a": mean_a, "mean_b": mean_b,
        });
        emit(&(serde_json::to_string_pretty(&v)? + "\n"))?;
    } else {
        let mut t = format!("relMSE  {:.6e}   (mean of (a-b)^2/(b^2+{}), b = reference)\n", m.rel_mse, m.rel_mse_eps);
        t += &format!("MSE     {:.6e}\n", m.mse);
        t += &format!("PSNR    {:.2} dB (peak 1.0)\n", m.psnr_db);
        let ratio: Vec<String> = (0..3).map(|c| if mean_b[c] > 0.0 { format!("{:.4}", mean_a[c] / mean_b[c]) } else { "n/a".into() }).collect();
        t += &format!("mean    a {:.4e} {:.4e} {:.4e}, b {:.4e} {:.4e} {:.4e} (RGB); a / b = {}\n", mean_a[0], mean_a[1], mean_a[2], mean_b[0], mean_b[1], mean_b[2], ratio.join(" "));
        if let Some(d) = &a.diff {
            t += &format!("diff    {}: per-pixel relative squared error, black = 0 to white = {scale:.3e} (colour bar along the bottom)\n", d.display());
        }
        emit(&t)?;
    }
    Ok(0)
}

/// `--inference`: a mode, and for `table:FILE` the fit table's path.
#[derive(Clone, Debug)]
struct InferenceArg {
    mode: InferenceMode,
    table: Option<PathBuf>,
}

impl InferenceArg {
    fn text(&self) -> String {
        match &self.table {
            Some(p) => format!("table:{}", p.display()),
            None => self.mode.name().to_string(),
        }
    }
}

fn parse_inference(s: &str) -> std::result::Result<InferenceArg, String> {
    match s {
        "inline" => Ok(InferenceArg { mode: InferenceMode::Inline, table: None }),
        "cached" => Ok(InferenceArg { mode: InferenceMode::Cached, table: None }),
        _ => match s.strip_prefix("table:") {
            Some(p) if !p.is_empty() => Ok(InferenceArg { mode: InferenceMode::Table, table: Some(PathBuf::from(p)) }),
            _ => Err(format!("`{s}` is not inline, cached or table:FILE")),
        },
    }
}

fn cmd_method_bench(a: MethodBenchArgs) -> Result<i32> {
    let threads = pool(a.threads)?.current_num_threads();
    let name = renderer::load(&a.scene)?.name;
    let output = a.output.clone().unwrap_or_else(|| PathBuf::from("bench").join(&name));
    let list = |v: &[u32]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",");
    let methods: Vec<&str> = a.methods.iter().map(|m| m.name()).collect();
    let command = format!(
        "renderer bench {} --width {} --height {} --spp {} --gt-spp {} --gt-seed {} --seed {} --max-depth {} --threads {threads} --methods {} --group-size {} --lod-fraction {} --lod-bounce-k {} --inference {} -o {}",
        a.scene, a.width, a.height, list(&a.spp), a.gt_spp, a.gt_seed, a.seed, a.max_depth, methods.join(","), a.group_size, a.lod_fraction, a.lod_bounce_k,
        a.inference.text(),
        output.display()
    );
    let cfg = renderer::bench::BenchConfig {
        scene: a.scene.clone(),
        width: a.width,
        height: a.height,
        spp: a.spp.clone(),
        gt_spp: a.gt_spp,
        gt_seed: a.gt_seed,
        seed: a.seed,
        max_depth: a.max_depth,
        threads,
        group_size: a.group_size,
        fraction: a.lod_fraction,
        bounce_k: a.lod_bounce_k,
        inference: a.inference.mode,
        fit_table: a.inference.table.clone(),
        methods: a.methods.clone(),
        output: output.clone(),
        fresh: a.fresh,
        command,
    };
    cfg.validate()?;
    let loaded = renderer::load(&a.scene)?;
    let pb = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(renderer::bench::total_tiles(&cfg, &loaded.name, &loaded.spec)) };
    pb.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} tiles, ETA {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    let quiet = a.quiet;
    on_ctrl_c("stopping after the tiles in flight", "exiting (the renders finished so far are cached)")?;
    let s = renderer::bench::run(&cfg, &CANCEL, &|| pb.inc(1), &|line: &str| {
        // A bar drawn to a terminal prints above itself; a hidden one (stderr not a terminal)
        // would swallow the line.
        if !quiet {
            if pb.is_hidden() {
                eprintln!("{line}");
            } else {
                pb.println(line);
            }
        }
    })?;
    pb.finish_and_clear();
    if !a.quiet {
        eprintln!(
            "ground truth noise (two halves): {:.4e} relMSE, {:.3} of the smallest measured relMSE{}",
            s.ground_truth_noise,
            s.ground_truth_noise_ratio,
            if s.ground_truth_noise_high { " (above 1/10: raise --gt-spp)" } else { "" }
        );
        for m in &s.methods {
            let paper = m.paper.last().map_or("–".to_string(), |p| format!("{:.2}× at {} spp", p.speedup, p.spp));
            eprintln!("{:<13} equal quality (paper): {paper}; equal quality (target): {}; equal time: {}", m.method.name(), m.equal_quality_text, m.equal_time_text);
        }
        eprintln!("wrote {}/{{bench.csv,bench.svg,speedup.svg,summary.json,table.md,index.html,ground-truth.exr}}", output.display());
        eprintln!("reproduce: {}", cfg.command);
    }
    Ok(0)
}

fn cmd_bench(a: BvhBenchArgs) -> Result<i32> {
    let loaded = renderer::load(&a.scene)?;
    let pool = pool(a.threads)?;
    let threads = pool.current_num_threads();
    let t = Instant::now();
    if matches!(a.method, Method::Lod) {
        bail!("bench-bvh --method lod is not supported: lod traces several BVHs per ray (use reference, naive or aggregated)");
    }
    let lod = LodOptions { method: a.method, group_size: a.group_size, ..LodOptions::default() };
    let scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, a.bvh, lod))?;
    let build_total = t.elapsed().as_secs_f64();
    let res = pool.install(|| renderer::bench::bench_traversal(&scene, a.rays));
    let nseg = scene.strands().segments.len().max(1) as f64;
    let v = serde_json::json!({
        "scene": loaded.name,
        "method": a.method,
        "threads": threads,
        "strands": scene.strand_count(),
        "segments": scene.strands().segments.len(),
        "scene_build_s": build_total,
        "bvh": a.bvh,
        "bvh_build_s": scene.timings().bvh_s,
        "bvh_nodes": scene.bvh().node_count(),
        "bvh_bytes": scene.bvh().bytes(),
        "bvh_bytes_per_segment": scene.bvh().bytes() as f64 / nseg,
        "geometry_bytes_per_segment": scene.geometry_bytes() as f64 / nseg,
        "primary_closest_rays_per_s": res.primary_per_s,
        "primary_traversal_rays_per_s": res.primary_traversal_per_s,
        "primary_hit_fraction": res.primary_hit_fraction,
        "secondary_closest_rays_per_s": res.secondary_per_s,
        "shadow_any_hit_rays_per_s": res.shadow_per_s,
        "primary_nodes_per_ray": res.primary_nodes_per_ray,
        "primary_prims_per_ray": res.primary_prims_per_ray,
        "secondary_prims_per_ray": res.secondary_prims_per_ray,
        "embree_raw_primary_rays_per_s": res.embree_raw_primary_per_s,
        "embree_raw_secondary_rays_per_s": res.embree_raw_secondary_per_s,
    });
    emit(&(serde_json::to_string_pretty(&v)? + "\n"))?;
    Ok(0)
}
