//! `renderer bench`: run time against error of every method (issue 6, MODEL.md §5–6).
//!
//! A converged ground truth is rendered once with `reference` (cached on disk, keyed by scene
//! name, a hash of the scene description, resolution, spp, seed and max depth), then each
//! method at a series of spp with a different seed (so its noise is independent of the ground
//! truth's). Every render is timed (render only; scene builds are reported apart) and compared
//! with the ground truth by relMSE (ε = 10⁻², [`crate::output::metrics`]). Outputs in the
//! output folder: `bench.csv`, `bench.svg` (log-log relMSE against seconds), `summary.json`,
//! `index.html` and PNGs of every method at its highest spp with false-colour difference images.
//!
//! **Speed-ups against `reference`.** The target error is the reference's relMSE at its highest
//! spp, reached at time t_ref. *Equal quality*: the time a method needs to reach the target,
//! interpolated linearly in (log t, log relMSE) between its two measurements around it
//! (extrapolated with relMSE ∝ 1/t below its lowest spp); speed-up = t_ref / t. Every method's
//! converged error floor (bias) b is estimated by a least-squares fit relMSE = b + v / spp over
//! its points (weighted by 1/relMSE², i.e. relative residuals). A method that does not get below
//! the target within its spp is "projected" when b is below the target: the fit meets the
//! target at spp* = v / (target − b), timed at its highest-spp seconds per spp (marked ≈ in the
//! report, an estimate from the fit, not a measurement); otherwise it is "not reached". *Equal time*: its relMSE at t_ref (interpolated the
//! same way, clamped to its last point) against the reference's; ratio = relMSE_ref /
//! relMSE_method (> 1: the method is better at equal time).
//!
//! **Interruption and resume.** Every finished method render is kept in `cache/` (its row as
//! JSON, then its image as EXR, each written to a temporary name and renamed; a render counts
//! as done once its EXR exists), keyed by everything that changes its pixels or its time: the
//! scene description, resolution, seed, max depth, thread count, LoD settings, inference mode,
//! the embedded model's metadata and the crate version. Ctrl-C (the caller's `cancel` flag)
//! stops the render in flight, which is discarded; running the same command again renders only
//! what is missing, and the rows it reuses say `"resumed": true` in `summary.json` (their seconds
//! are those of the run that rendered them). `--fresh` ignores every cached render, the ground
//! truth included, and overwrites them. The key does not cover the code itself: after changing
//! the renderer, use `--fresh`.

use crate::lod::{InferenceMode, LodOptions, LodRule, Method};
use crate::output;
use crate::render::{render, Image, Settings};
use crate::scene::{LevelReport, Scene};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// A method as the bench runs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BenchMethod {
    Reference,
    Naive,
    Aggregated,
    /// `lod` with the footprint rule.
    LodFootprint,
    /// `lod` with the footprint + bounce rule.
    LodBounce,
}

impl BenchMethod {
    pub fn name(self) -> &'static str {
        match self {
            BenchMethod::Reference => "reference",
            BenchMethod::Naive => "naive",
            BenchMethod::Aggregated => "aggregated",
            BenchMethod::LodFootprint => "lod-footprint",
            BenchMethod::LodBounce => "lod-bounce",
        }
    }
    fn colour(self) -> &'static str {
        match self {
            BenchMethod::Reference => "#222222",
            BenchMethod::Naive => "#d62728",
            BenchMethod::Aggregated => "#1f77b4",
            BenchMethod::LodFootprint => "#ff7f0e",
            BenchMethod::LodBounce => "#2ca02c",
        }
    }
    fn lod(self, c: &BenchConfig) -> LodOptions {
        let (method, rule) = match self {
            BenchMethod::Reference => (Method::Reference, LodRule::default()),
            BenchMethod::Naive => (Method::Naive, LodRule::default()),
            BenchMethod::Aggregated => (Method::Aggregated, LodRule::default()),
            BenchMethod::LodFootprint => (Method::Lod, LodRule::Footprint),
            BenchMethod::LodBounce => (Method::Lod, LodRule::Bounce),
        };
        LodOptions {
            method,
            group_size: c.group_size,
            rule,
            fraction: c.fraction,
            image_height: c.height,
            build_all_levels: false,
            bounce_k: c.bounce_k,
            inference: c.inference,
        }
    }
}

/// Default methods, in the order they run.
pub const DEFAULT_METHODS: [BenchMethod; 5] =
    [BenchMethod::Reference, BenchMethod::Naive, BenchMethod::Aggregated, BenchMethod::LodFootprint, BenchMethod::LodBounce];

/// Everything a bench run depends on.
#[derive(Clone, Debug, Serialize)]
pub struct BenchConfig {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    /// The spp series each method is rendered at (ascending, distinct).
    pub spp: Vec<u32>,
    pub gt_spp: u32,
    pub gt_seed: u64,
    /// Seed of the method renders (must differ from `gt_seed`).
    pub seed: u64,
    pub max_depth: u32,
    pub threads: usize,
    pub group_size: u32,
    pub fraction: f64,
    /// K of the `lod-bounce` floor level.
    pub bounce_k: u32,
    pub inference: InferenceMode,
    pub methods: Vec<BenchMethod>,
    pub output: PathBuf,
    /// Re-render everything, ignoring (and overwriting) the cached renders.
    pub fresh: bool,
    /// The command line that reproduces the run (for the report).
    pub command: String,
}

impl BenchConfig {
    /// Checks the settings; the messages name the flags.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 32768 || self.height > 32768 {
            bail!("--width and --height must be in [1, 32768], got {}x{}", self.width, self.height);
        }
        if self.spp.is_empty() || self.spp.contains(&0) {
            bail!("--spp must be a comma-separated list of integers >= 1");
        }
        if self.spp.windows(2).any(|w| w[0] >= w[1]) {
            bail!("--spp must be strictly increasing, got {:?}", self.spp);
        }
        if self.gt_spp == 0 {
            bail!("--gt-spp must be at least 1");
        }
        if self.seed == self.gt_seed {
            bail!("--seed and --gt-seed must differ (the ground truth's noise would be correlated with the methods'), both are {}", self.seed);
        }
        if self.methods.is_empty() {
            bail!("--methods must name at least one method");
        }
        if let Some(m) = self.methods.iter().enumerate().find(|(i, m)| self.methods[..*i].contains(m)).map(|(_, m)| m) {
            bail!("--methods names `{}` twice", m.name());
        }
        if self.max_depth == 0 {
            bail!("--max-depth must be at least 1");
        }
        self.methods[0].lod(self).validate()?;
        Ok(())
    }
}

/// One render of one method.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    pub method: BenchMethod,
    pub spp: u32,
    /// Render seconds (scene build excluded).
    pub seconds: f64,
    pub rel_mse: f64,
    pub mse: f64,
    pub bounces_per_path: f64,
    pub strands: u64,
    pub segments: u64,
    pub network_calls: u64,
    /// Fur hits per LoD level.
    pub level_hits: [u64; 4],
    /// Read from the cache of an earlier, interrupted or identical run (not rendered now).
    #[serde(default)]
    pub resumed: bool,
}

/// When a method reaches the target error.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Reach {
    /// Interpolated between two measurements.
    Reached { seconds: f64 },
    /// Already below the target at its lowest spp: extrapolated with relMSE ∝ 1/t.
    Extrapolated { seconds: f64 },
    /// Not reached within its spp, but its fitted floor is below the target: where the fit
    /// b + v/spp meets the target, timed at its measured seconds per spp ([`projected_reach`]).
    Projected { seconds: f64, spp: f64 },
    NotReached,
}

/// Per-method results.
#[derive(Clone, Debug, Serialize)]
pub struct MethodSummary {
    pub method: BenchMethod,
    pub build_s: f64,
    pub strands: u64,
    pub source_strands: u64,
    pub segments: u64,
    pub geometry_bytes: u64,
    /// `lod` methods: every asset's levels (built or not, width, build time, bytes).
    pub levels: Option<Vec<LevelReport>>,
    /// Least-squares relMSE = b + v/spp: b, the converged error floor estimate.
    pub bias_floor: f64,
    pub equal_quality: Reach,
    /// t_ref / time to reach the target (None when not reached).
    pub equal_quality_speedup: Option<f64>,
    /// relMSE at the reference's highest-spp time, and relMSE_ref / that.
    pub rel_mse_at_reference_time: f64,
    pub equal_time_ratio: f64,
    /// Human-readable versions of the two speed-ups.
    pub equal_quality_text: String,
    pub equal_time_text: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct GroundTruth {
    pub path: PathBuf,
    /// Whether it was read from the cache (no render).
    pub cached: bool,
    /// Its render seconds (when rendered in this run, or recorded next to the cached file).
    pub render_s: Option<f64>,
    pub spp: u32,
    pub seed: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub config: BenchConfig,
    pub ground_truth: GroundTruth,
    /// The reference's relMSE at its highest spp and that render's seconds.
    pub target_rel_mse: Option<f64>,
    pub target_seconds: Option<f64>,
    pub default_lod_rule: LodRule,
    pub model: crate::ModelInfo,
    pub diff_scale: f64,
    pub rows: Vec<Row>,
    pub methods: Vec<MethodSummary>,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// `name` with every character other than ASCII letters, digits, `-` and `_` replaced by `_`.
fn file_safe(name: &str) -> String {
    name.chars().map(|ch| if ch.is_ascii_alphanumeric() || ch == '-' || ch == '_' { ch } else { '_' }).collect()
}

/// The cache file of the ground truth for `c` and the scene description `spec`.
pub fn ground_truth_path(c: &BenchConfig, name: &str, spec: &crate::SceneSpec) -> PathBuf {
    let hash = fnv1a(format!("{spec:?}").as_bytes());
    let safe = file_safe(name);
    c.output.join("cache").join(format!(
        "gt-{safe}-{hash:016x}-{}x{}-spp{}-seed{}-depth{}.exr",
        c.width, c.height, c.gt_spp, c.gt_seed, c.max_depth
    ))
}

/// The cache files (row JSON, image EXR) of one method render for `c` and scene `spec`.
pub fn render_cache_paths(c: &BenchConfig, name: &str, spec: &crate::SceneSpec, m: BenchMethod, spp: u32) -> (PathBuf, PathBuf) {
    let meta = inference::default_model().metadata();
    let key = format!(
        "{spec:?}|{}x{}|seed {}|depth {}|threads {}|group {}|fraction {}|bounce {}|{:?}|{meta:?}|{}",
        c.width,
        c.height,
        c.seed,
        c.max_depth,
        c.threads,
        c.group_size,
        c.fraction,
        c.bounce_k,
        c.inference,
        env!("CARGO_PKG_VERSION")
    );
    let safe = file_safe(name);
    let stem = format!("run-{safe}-{:016x}-{}-spp{spp}", fnv1a(key.as_bytes()), m.name());
    let dir = c.output.join("cache");
    (dir.join(format!("{stem}.json")), dir.join(format!("{stem}.exr")))
}

/// A cached method render, if complete (its EXR exists) and readable.
fn cached_render(c: &BenchConfig, json: &Path, exr: &Path, need_pixels: bool) -> Result<Option<(Row, Option<Vec<bcsdf::Rgb>>)>> {
    if c.fresh || !exr.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(json).with_context(|| format!("cached render {} has no readable row {}", exr.display(), json.display()))?;
    let mut row: Row = serde_json::from_str(&text).with_context(|| format!("cached row {} is malformed (delete it or use --fresh)", json.display()))?;
    row.resumed = true;
    let px = if need_pixels {
        let (w, h, px) = output::read_exr(exr)?;
        if (w, h) != (c.width, c.height) {
            bail!("cached render {} is {w}x{h}, expected {}x{}", exr.display(), c.width, c.height);
        }
        Some(px)
    } else {
        None
    };
    Ok(Some((row, px)))
}

/// The error an interrupted bench returns (its renders so far are cached).
pub fn interrupted_message(c: &BenchConfig, done: usize) -> String {
    format!(
        "interrupted: {done} of {} method renders are done and cached in {}; run the same command again to resume",
        c.methods.len() * c.spp.len(),
        c.output.join("cache").display()
    )
}

/// Tiles a bench run will render (for a progress bar): the renders not found in the cache.
pub fn total_tiles(c: &BenchConfig, name: &str, spec: &crate::SceneSpec) -> u64 {
    let per = c.width.div_ceil(16) as u64 * c.height.div_ceil(16) as u64;
    let gt = (c.fresh || !ground_truth_path(c, name, spec).exists()) as u64;
    let mut renders = 0u64;
    for &m in &c.methods {
        for &spp in &c.spp {
            renders += (c.fresh || !render_cache_paths(c, name, spec, m, spp).1.exists()) as u64;
        }
    }
    per * (renders + gt)
}

/// Points (seconds, relMSE) interpolated linearly in log-log at `x` (a time) between `a` and `b`.
fn loglog(a: (f64, f64), b: (f64, f64), x: f64) -> f64 {
    let (la, lb) = (a.0.ln(), b.0.ln());
    if (lb - la).abs() < 1e-300 {
        return a.1;
    }
    let f = (x.ln() - la) / (lb - la);
    (a.1.ln() + f * (b.1.ln() - a.1.ln())).exp()
}

/// The time at which the curve `points` (seconds, relMSE; in spp order) first reaches `target`.
pub fn time_to_reach(points: &[(f64, f64)], target: f64) -> Reach {
    let Some(i) = points.iter().position(|p| p.1 <= target) else { return Reach::NotReached };
    if i == 0 {
        let (t0, e0) = points[0];
        return Reach::Extrapolated { seconds: t0 * e0 / target };
    }
    let (a, b) = (points[i - 1], points[i]);
    // Invert the log-log line through a and b at relMSE = target.
    let (la, lb) = (a.1.ln(), b.1.ln());
    let f = if (lb - la).abs() > 1e-300 { (target.ln() - la) / (lb - la) } else { 1.0 };
    Reach::Reached { seconds: (a.0.ln() + f * (b.0.ln() - a.0.ln())).exp() }
}

/// relMSE of the curve at time `t` (log-log interpolation; relMSE ∝ 1/t before its first point,
/// its last value after its last point). The flag says whether `t` was outside the points.
pub fn error_at(points: &[(f64, f64)], t: f64) -> (f64, bool) {
    let Some(first) = points.first() else { return (f64::NAN, true) };
    if t <= first.0 {
        return (first.1 * first.0 / t, t < first.0);
    }
    for w in points.windows(2) {
        if t <= w[1].0 {
            return (loglog(w[0], w[1], t), false);
        }
    }
    (points[points.len() - 1].1, true)
}

/// Least-squares fit relMSE = b + v / spp, each point weighted by 1/relMSE² (relative
/// residuals, so the noisy low-spp points do not dominate); returns b ≥ 0.
pub fn bias_floor(spp_err: &[(u32, f64)]) -> f64 {
    floor_fit(spp_err).0
}

/// The fit of [`bias_floor`]: (b, v), b ≥ 0 (v = 0 when there are fewer than two points).
pub fn floor_fit(spp_err: &[(u32, f64)]) -> (f64, f64) {
    let pts: Vec<(f64, f64, f64)> = spp_err.iter().filter(|p| p.1 > 0.0 && p.1.is_finite()).map(|p| (1.0 / p.0 as f64, p.1, 1.0 / (p.1 * p.1))).collect();
    if pts.len() < 2 {
        return (spp_err.first().map_or(0.0, |p| p.1.max(0.0)), 0.0);
    }
    let sw: f64 = pts.iter().map(|p| p.2).sum();
    let mx = pts.iter().map(|p| p.2 * p.0).sum::<f64>() / sw;
    let my = pts.iter().map(|p| p.2 * p.1).sum::<f64>() / sw;
    let sxx: f64 = pts.iter().map(|p| p.2 * (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = pts.iter().map(|p| p.2 * (p.0 - mx) * (p.1 - my)).sum();
    let v = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    ((my - v * mx).max(0.0), v)
}

/// For a method that does not reach `target` within its measured spp but whose fitted floor b
/// is below it: the spp at which the fit b + v/spp meets the target and the time that takes at
/// its measured seconds per spp (from its highest spp). None when the fit cannot get there
/// (including a floor within 0.1 % of the target).
pub fn projected_reach(spp_err: &[(u32, f64)], last: (u32, f64), target: f64) -> Option<(f64, f64)> {
    let (b, v) = floor_fit(spp_err);
    // A floor within 0.1 % of the target projects to an arbitrarily large spp: not meaningful.
    if !(b < 0.999 * target && v > 0.0 && last.0 > 0 && last.1 > 0.0 && target.is_finite()) {
        return None;
    }
    let spp = v / (target - b);
    let seconds = last.1 * spp / last.0 as f64;
    (spp.is_finite() && seconds.is_finite()).then_some((spp, seconds))
}

fn render_on(pool: &rayon::ThreadPool, scene: &Scene, s: &Settings, cancel: &AtomicBool, tick: &(dyn Fn() + Sync)) -> Image {
    pool.install(|| render(scene, s, cancel, tick))
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * q) as usize).min(v.len() - 1)]
}

/// Runs the bench (see the module documentation). `tick` is called after every rendered tile;
/// `cancel` stops it (the error says how many renders are cached for the next run).
pub fn run(c: &BenchConfig, cancel: &AtomicBool, tick: &(dyn Fn() + Sync), log: &dyn Fn(&str)) -> Result<Summary> {
    c.validate()?;
    let loaded = crate::load(&c.scene)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(c.threads.max(1)).build().context("cannot start the thread pool")?;
    std::fs::create_dir_all(&c.output).with_context(|| format!("cannot create folder {}", c.output.display()))?;
    let settings = |spp: u32, seed: u64| Settings { width: c.width, height: c.height, spp, max_depth: c.max_depth, seed, tile: 16 };

    // Ground truth: read from the cache or render and cache it.
    let gt_path = ground_truth_path(c, &loaded.name, &loaded.spec);
    // Its render time sits next to it, so a cached run can still report it.
    let gt_time_path = gt_path.with_extension("render_s.txt");
    let (gt, ground_truth) = if gt_path.exists() && !c.fresh {
        let (w, h, px) = output::read_exr(&gt_path)?;
        if (w, h) != (c.width, c.height) {
            bail!("cached ground truth {} is {w}x{h}, expected {}x{}", gt_path.display(), c.width, c.height);
        }
        let render_s = std::fs::read_to_string(&gt_time_path).ok().and_then(|t| t.trim().parse::<f64>().ok()).filter(|t| t.is_finite());
        log(&format!("ground truth: cached {}", gt_path.display()));
        (px, GroundTruth { path: gt_path, cached: true, render_s, spp: c.gt_spp, seed: c.gt_seed })
    } else {
        let lod = BenchMethod::Reference.lod(c);
        let scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, Default::default(), lod))?;
        let img = render_on(&pool, &scene, &settings(c.gt_spp, c.gt_seed), cancel, tick);
        if img.interrupted {
            bail!("interrupted while rendering the ground truth (nothing cached yet); run the same command again to start over");
        }
        // The time first: a cache entry is complete once its EXR exists.
        write_text(&gt_time_path, &format!("{}\n", img.render_s))?;
        output::write_exr(&gt_path, img.width, img.height, &img.pixels)?;
        log(&format!("ground truth: {} spp in {:.1} s, cached as {}", c.gt_spp, img.render_s, gt_path.display()));
        // Compared as stored (f32), so a run gives the same errors whether its ground truth was
        // rendered now or read from the cache.
        let stored: Vec<bcsdf::Rgb> = img.pixels.iter().map(|p| bcsdf::Rgb(p.0.map(|v| v as f32 as f64))).collect();
        (stored, GroundTruth { path: gt_path, cached: false, render_s: Some(img.render_s), spp: c.gt_spp, seed: c.gt_seed })
    };
    output::write_png(&c.output.join("ground-truth.png"), c.width, c.height, &gt, 0.0, output::ToneMap::Aces)?;

    let mut rows = Vec::new();
    let mut builds = Vec::new();
    let mut finals: Vec<(BenchMethod, Vec<bcsdf::Rgb>)> = Vec::new();
    let top_spp = *c.spp.last().expect("validated: --spp is not empty");
    for &m in &c.methods {
        let t = Instant::now();
        let scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, Default::default(), m.lod(c)))?;
        let build_s = t.elapsed().as_secs_f64();
        let levels = (m.lod(c).method == Method::Lod).then(|| scene.level_report());
        builds.push((m, build_s, scene.strands, scene.source_strands, scene.segments.len() as u64, scene.geometry_bytes() as u64, levels));
        for &spp in &c.spp {
            let (json, exr) = render_cache_paths(c, &loaded.name, &loaded.spec, m, spp);
            let (row, pixels) = match cached_render(c, &json, &exr, spp == top_spp)? {
                Some(hit) => hit,
                None => {
                    let img = render_on(&pool, &scene, &settings(spp, c.seed), cancel, tick);
                    if img.interrupted {
                        bail!("{}", interrupted_message(c, rows.len()));
                    }
                    let met = output::metrics(&img.pixels, &gt);
                    let k = img.counters;
                    let row = Row {
                        method: m,
                        spp,
                        seconds: img.render_s,
                        rel_mse: met.rel_mse,
                        mse: met.mse,
                        bounces_per_path: if k.paths > 0 { k.bounces as f64 / k.paths as f64 } else { 0.0 },
                        strands: scene.strands,
                        segments: scene.segments.len() as u64,
                        network_calls: k.network_calls,
                        level_hits: k.level_hits,
                        resumed: false,
                    };
                    // The row first: a cache entry is complete once its EXR exists.
                    write_text(&json, &(serde_json::to_string(&row)? + "\n"))?;
                    output::write_exr(&exr, img.width, img.height, &img.pixels)?;
                    (row, Some(img.pixels))
                }
            };
            log(&format!(
                "{:<13} {:>4} spp: {:>7.2} s, relMSE {:.4e}, {:.2} bounces/path{}",
                m.name(),
                spp,
                row.seconds,
                row.rel_mse,
                row.bounces_per_path,
                if row.resumed { " (cached)" } else { "" }
            ));
            rows.push(row);
            if let (true, Some(px)) = (spp == top_spp, pixels) {
                finals.push((m, px));
            }
        }
    }

    // Images at the highest spp and their difference images on one common scale.
    let maps: Vec<Vec<f64>> = finals.iter().map(|(_, px)| output::rel_error_map(px, &gt)).collect();
    let pooled: Vec<f64> = maps.iter().flatten().copied().collect();
    let diff_scale = {
        let p = percentile(&pooled, 0.99);
        if p > 0.0 { p } else { 1e-6 }
    };
    for ((m, px), map) in finals.iter().zip(&maps) {
        output::write_png(&c.output.join(format!("{}.png", m.name())), c.width, c.height, px, 0.0, output::ToneMap::Aces)?;
        output::write_error_png(&c.output.join(format!("{}-diff.png", m.name())), c.width, c.height, map, diff_scale)?;
    }

    // Speed-ups.
    let curve = |m: BenchMethod| -> Vec<(f64, f64)> { rows.iter().filter(|r| r.method == m).map(|r| (r.seconds, r.rel_mse)).collect() };
    let reference = curve(BenchMethod::Reference);
    let target = reference.last().copied();
    let mut methods = Vec::new();
    for (m, build_s, strands, source_strands, segments, geometry_bytes, levels) in builds {
        let pts = curve(m);
        let spp_err: Vec<(u32, f64)> = rows.iter().filter(|r| r.method == m).map(|r| (r.spp, r.rel_mse)).collect();
        let floor = bias_floor(&spp_err);
        let (reach, speedup, at_ref, ratio, eq_text, et_text) = match target {
            Some((t_ref, e_ref)) => {
                let last = rows.iter().filter(|r| r.method == m).last().map(|r| (r.spp, r.seconds));
                let reach = match (time_to_reach(&pts, e_ref), last) {
                    (Reach::NotReached, Some(last)) => match projected_reach(&spp_err, last, e_ref) {
                        Some((spp, seconds)) => Reach::Projected { seconds, spp },
                        None => Reach::NotReached,
                    },
                    (r, _) => r,
                };
                let speedup = match reach {
                    Reach::Reached { seconds } | Reach::Extrapolated { seconds } | Reach::Projected { seconds, .. } => Some(t_ref / seconds),
                    Reach::NotReached => None,
                };
                let eq_text = match (reach, speedup) {
                    (Reach::Reached { seconds }, Some(s)) => format!("{s:.2}× ({seconds:.2} s)"),
                    (Reach::Extrapolated { seconds }, Some(s)) => format!("{s:.2}× ({seconds:.2} s, extrapolated below its lowest spp)"),
                    (Reach::Projected { seconds, spp }, Some(s)) => format!("≈ {s:.2}× ({seconds:.2} s at ≈ {spp:.0} spp, projected from its error floor fit)"),
                    _ if floor > e_ref => format!("not reached (error floor ≈ {floor:.3e} > {e_ref:.3e})"),
                    _ => "not reached within the measured spp".to_string(),
                };
                let (e_at, outside) = error_at(&pts, t_ref);
                let ratio = e_ref / e_at;
                let et_text = format!("{ratio:.2}× lower relMSE{}", if outside { " (outside its measured times)" } else { "" });
                (reach, speedup, e_at, ratio, eq_text, et_text)
            }
            None => (Reach::NotReached, None, f64::NAN, f64::NAN, "no reference in the run".into(), "no reference in the run".into()),
        };
        methods.push(MethodSummary {
            method: m,
            build_s,
            strands,
            source_strands,
            segments,
            geometry_bytes,
            levels,
            bias_floor: floor,
            equal_quality: reach,
            equal_quality_speedup: speedup,
            rel_mse_at_reference_time: at_ref,
            equal_time_ratio: ratio,
            equal_quality_text: eq_text,
            equal_time_text: et_text,
        });
    }
    let meta = inference::default_model().metadata();
    let get = |k: &str| meta.get(k).cloned().unwrap_or_default();
    let summary = Summary {
        config: c.clone(),
        ground_truth,
        target_rel_mse: target.map(|t| t.1),
        target_seconds: target.map(|t| t.0),
        default_lod_rule: LodRule::default(),
        model: crate::ModelInfo { path: "embedded".into(), training_data_source: get("training_data_source"), placeholder: get("note").contains("PLACEHOLDER") },
        diff_scale,
        rows,
        methods,
    };
    write_outputs(&summary)?;
    Ok(summary)
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    output::write_atomic(path, |tmp| std::fs::write(tmp, text).with_context(|| format!("cannot write {}", path.display())))
}

fn write_outputs(s: &Summary) -> Result<()> {
    let out = &s.config.output;
    let mut csv = String::from("method,spp,seconds,rel_mse,mse,bounces_per_path,strands,segments,network_calls\n");
    for r in &s.rows {
        let _ = writeln!(csv, "{},{},{:.6},{:.6e},{:.6e},{:.4},{},{},{}", r.method.name(), r.spp, r.seconds, r.rel_mse, r.mse, r.bounces_per_path, r.strands, r.segments, r.network_calls);
    }
    write_text(&out.join("bench.csv"), &csv)?;
    write_text(&out.join("bench.svg"), &plot_svg(s))?;
    // serde_json writes non-finite numbers (no reference in the run) as null.
    let v = serde_json::to_value(s)?;
    write_text(&out.join("summary.json"), &(serde_json::to_string_pretty(&v)? + "\n"))?;
    write_text(&out.join("index.html"), &html(s))?;
    write_text(&out.join("table.md"), &markdown_table(s))?;
    Ok(())
}

/// The per-method table as Markdown (what the READMEs and notes quote), with the command.
pub fn markdown_table(s: &Summary) -> String {
    let mut o = String::new();
    let target = match (s.target_rel_mse, s.target_seconds) {
        (Some(e), Some(t)) => format!("target relMSE {e:.4} = reference at its top spp in {t:.2} s"),
        _ => "no reference in the run".to_string(),
    };
    let _ = writeln!(o, "**{}** (`{}`; {target}):\n", s.config.scene, s.config.command);
    let top = s.config.spp.last().copied().unwrap_or(0);
    let prev = s.config.spp.iter().rev().nth(1).copied().unwrap_or(top);
    let _ = writeln!(
        o,
        "| method | strands | segments | build s | s @ {prev} / {top} spp | relMSE @ {prev} / {top} spp | bounces/path | error floor | equal quality | equal time |"
    );
    o += "|---|---|---|---|---|---|---|---|---|---|\n";
    for m in &s.methods {
        let at = |spp: u32| s.rows.iter().find(|r| r.method == m.method && r.spp == spp);
        let (a, b) = (at(prev), at(top));
        let secs = |r: Option<&Row>| r.map_or("–".into(), |r| format!("{:.2}", r.seconds));
        let err = |r: Option<&Row>| r.map_or("–".into(), |r| format!("{:.4}", r.rel_mse));
        let _ = writeln!(
            o,
            "| {} | {} | {} | {:.2} | {} / {} | {} / {} | {:.2} | {:.4} | {} | {} |",
            m.method.name(),
            m.strands,
            m.segments,
            m.build_s,
            secs(a),
            secs(b),
            err(a),
            err(b),
            b.map_or(0.0, |r| r.bounces_per_path),
            m.bias_floor,
            m.equal_quality_text,
            m.equal_time_text
        );
    }
    o
}

/// The log-log chart of relMSE against seconds, one polyline per method.
fn plot_svg(s: &Summary) -> String {
    let (w, h, ml, mr, mt, mb) = (720.0, 460.0, 80.0, 170.0, 40.0, 55.0);
    let pts: Vec<(f64, f64)> = s.rows.iter().filter(|r| r.seconds > 0.0 && r.rel_mse > 0.0).map(|r| (r.seconds.log10(), r.rel_mse.log10())).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if !(x0.is_finite() && y0.is_finite()) {
        (x0, x1, y0, y1) = (-1.0, 1.0, -3.0, 0.0);
    }
    let (x0, x1, y0, y1) = (x0.floor(), x1.ceil().max(x0.floor() + 1.0), y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let px = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut o = String::new();
    let _ = writeln!(o, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(o, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(o, r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}: relMSE against render time ({}×{}, {} threads)</text>"#, (w - mr + ml) / 2.0, esc(&s.config.scene), s.config.width, s.config.height, s.config.threads);
    for d in (x0 as i32)..=(x1 as i32) {
        let x = px(d as f64);
        let _ = writeln!(o, r##"<line x1="{x:.1}" y1="{mt}" x2="{x:.1}" y2="{}" stroke="#ddd"/><text x="{x:.1}" y="{}" text-anchor="middle">{}</text>"##, h - mb, h - mb + 16.0, tick(d));
    }
    for d in (y0 as i32)..=(y1 as i32) {
        let y = py(d as f64);
        let _ = writeln!(o, r##"<line x1="{ml}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##, w - mr, ml - 6.0, y + 4.0, tick(d));
    }
    let _ = writeln!(o, r#"<line x1="{ml}" y1="{}" x2="{}" y2="{}" stroke="black"/><line x1="{ml}" y1="{mt}" x2="{ml}" y2="{}" stroke="black"/>"#, h - mb, w - mr, h - mb, h - mb);
    let _ = writeln!(o, r#"<text x="{}" y="{}" text-anchor="middle">render time (s)</text>"#, (w - mr + ml) / 2.0, h - 12.0);
    let _ = writeln!(o, r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">relMSE vs ground truth</text>"#, (h - mb + mt) / 2.0, (h - mb + mt) / 2.0);
    if let Some(t) = s.target_rel_mse.filter(|t| *t > 0.0) {
        let y = py(t.log10());
        if (mt..=h - mb).contains(&y) {
            let _ = writeln!(o, r##"<line x1="{ml}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#888" stroke-dasharray="5,4"/><text x="{}" y="{:.1}" fill="#666">reference at {} spp</text>"##, w - mr, ml + 4.0, y - 4.0, s.config.spp.last().copied().unwrap_or(0));
        }
    }
    for (i, m) in s.config.methods.iter().enumerate() {
        let p: Vec<String> = s.rows.iter().filter(|r| r.method == *m && r.seconds > 0.0 && r.rel_mse > 0.0).map(|r| format!("{:.1},{:.1}", px(r.seconds.log10()), py(r.rel_mse.log10()))).collect();
        let _ = writeln!(o, r#"<polyline fill="none" stroke="{}" stroke-width="2" points="{}"/>"#, m.colour(), p.join(" "));
        for q in &p {
            let (a, b) = q.split_once(',').unwrap_or(("0", "0"));
            let _ = writeln!(o, r#"<circle cx="{a}" cy="{b}" r="3" fill="{}"/>"#, m.colour());
        }
        let ly = mt + 10.0 + 20.0 * i as f64;
        let _ = writeln!(o, r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{}" stroke-width="2"/><text x="{}" y="{}">{}</text>"#, w - mr + 12.0, w - mr + 36.0, m.colour(), w - mr + 42.0, ly + 4.0, m.name());
    }
    o += "</svg>\n";
    o
}

fn tick(decade: i32) -> String {
    if (-2..=3).contains(&decade) { format!("{}", 10f64.powi(decade)) } else { format!("1e{decade}") }
}

fn esc(t: &str) -> String {
    t.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn html(s: &Summary) -> String {
    let c = &s.config;
    let mut o = String::new();
    let _ = writeln!(o, "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>bench: {}</title>", esc(&c.scene));
    o += "<style>body{font-family:sans-serif;margin:2em;max-width:1200px} table{border-collapse:collapse} td,th{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#f3f3f3} figure{display:inline-block;margin:4px;text-align:center} figcaption{font-size:12px} img{image-rendering:pixelated;width:256px} code{background:#f3f3f3;padding:2px}</style></head><body>\n";
    let _ = writeln!(o, "<h1>renderer bench: {}</h1>", esc(&c.scene));
    let _ = writeln!(o, "<p>Reproduce: <code>{}</code></p>", esc(&c.command));
    let _ = writeln!(
        o,
        "<p>{}×{}, spp {:?}, max depth {}, {} threads, seed {} (ground truth: reference, {} spp, seed {}, {}). Network: embedded model (<code>training_data_source = {}</code>{}). relMSE = mean (a−b)²/(b²+10⁻²). Times are render seconds (scene builds apart).</p>",
        c.width, c.height, c.spp, c.max_depth, c.threads, c.seed, s.ground_truth.spp, s.ground_truth.seed,
        match (s.ground_truth.cached, s.ground_truth.render_s) {
            (false, Some(t)) => format!("rendered in {t:.1} s"),
            (true, Some(t)) => format!("read from the cache; it rendered in {t:.1} s"),
            _ => "read from the cache".to_string(),
        },
        esc(&s.model.training_data_source), if s.model.placeholder { ", a placeholder" } else { "" }
    );
    if let (Some(t), Some(e)) = (s.target_seconds, s.target_rel_mse) {
        let _ = writeln!(o, "<p>Target: the reference's relMSE at {} spp, {e:.4e}, reached in {t:.2} s. The default <code>--lod-rule</code> is <b>{}</b>.</p>", c.spp.last().copied().unwrap_or(0), format!("{:?}", s.default_lod_rule).to_lowercase());
    }
    o += "<h2>Speed-ups against reference</h2>\n<table><tr><th>method</th><th>strands</th><th>segments</th><th>build s</th><th>bounces/path</th><th>relMSE at top spp</th><th>error floor</th><th>equal quality</th><th>equal time (at the reference's top-spp time)</th></tr>\n";
    for m in &s.methods {
        let last = s.rows.iter().rfind(|r| r.method == m.method);
        let _ = writeln!(
            o,
            "<tr><td style=\"text-align:left\">{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.2}</td><td>{:.4e}</td><td>{:.3e}</td><td style=\"text-align:left\">{}</td><td style=\"text-align:left\">{}</td></tr>",
            m.method.name(), m.strands, m.segments, m.build_s, last.map_or(0.0, |r| r.bounces_per_path), last.map_or(f64::NAN, |r| r.rel_mse), m.bias_floor, esc(&m.equal_quality_text), esc(&m.equal_time_text)
        );
    }
    o += "</table>\n<h2>relMSE against time</h2>\n<p><img src=\"bench.svg\" style=\"width:720px;image-rendering:auto\" alt=\"log-log plot\"></p>\n";
    let _ = writeln!(o, "<h2>Images at {} spp and their errors</h2>\n<p>Difference images: per-pixel relative squared error against the ground truth, black = 0 to white = {:.3e} (the 99th percentile over all methods; colour bar along the bottom).</p>", c.spp.last().copied().unwrap_or(0), s.diff_scale);
    o += "<div><figure><img src=\"ground-truth.png\"><figcaption>ground truth</figcaption></figure>";
    for m in &c.methods {
        let _ = write!(o, "<figure><img src=\"{0}.png\"><figcaption>{0}</figcaption></figure>", m.name());
    }
    o += "</div>\n<div><figure style=\"width:256px\"></figure>";
    for m in &c.methods {
        let _ = write!(o, "<figure><img src=\"{0}-diff.png\"><figcaption>{0}: difference</figcaption></figure>", m.name());
    }
    o += "</div>\n<h2>Every render</h2>\n<p>Also in <a href=\"bench.csv\">bench.csv</a>; everything in <a href=\"summary.json\">summary.json</a>.</p>\n<table><tr><th>method</th><th>spp</th><th>seconds</th><th>relMSE</th><th>bounces/path</th><th>network calls</th><th>fur hits per level 0/1/2/3</th></tr>\n";
    for r in &s.rows {
        let _ = writeln!(o, "<tr><td style=\"text-align:left\">{}</td><td>{}</td><td>{:.3}</td><td>{:.4e}</td><td>{:.3}</td><td>{}</td><td>{:?}</td></tr>", r.method.name(), r.spp, r.seconds, r.rel_mse, r.bounces_per_path, r.network_calls, r.level_hits);
    }
    o += "</table>\n";
    for m in s.methods.iter().filter(|m| m.levels.is_some()) {
        let _ = writeln!(o, "<h2>{}: levels</h2>\n<table><tr><th>asset</th><th>level</th><th>K</th><th>built</th><th>median width</th><th>strands</th><th>segments</th><th>aggregate s</th><th>BVH s</th><th>bytes</th></tr>", m.method.name());
        for l in m.levels.iter().flatten() {
            let _ = writeln!(o, "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.3e}</td><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{}</td></tr>", l.asset, l.level, l.k, l.built, l.width, l.strands, l.segments, l.aggregate_s, l.bvh_build_s, l.bytes);
        }
        o += "</table>\n";
    }
    o += "</body></html>\n";
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reach_interpolates_in_log_log_and_says_not_reached() {
        let pts = [(1.0, 0.1), (2.0, 0.05), (4.0, 0.025)];
        assert_eq!(time_to_reach(&pts, 0.2), Reach::Extrapolated { seconds: 0.5 });
        match time_to_reach(&pts, 0.035355339) {
            Reach::Reached { seconds } => assert!((seconds - 2f64.powf(1.5)).abs() < 1e-6, "{seconds}"),
            r => panic!("{r:?}"),
        }
        assert_eq!(time_to_reach(&pts, 0.01), Reach::NotReached);
        let (e, outside) = error_at(&pts, 2f64.powf(1.5));
        assert!((e - 0.035355339).abs() < 1e-6 && !outside);
        assert_eq!(error_at(&pts, 8.0), (0.025, true));
        // e = 0.01 + 0.1 / spp: the fit recovers the floor.
        let spp_err: Vec<(u32, f64)> = [1u32, 2, 4, 8, 16].iter().map(|&s| (s, 0.01 + 0.1 / s as f64)).collect();
        assert!((bias_floor(&spp_err) - 0.01).abs() < 1e-12);
        // The same curve meets 0.015 at 20 spp: at 0.5 s per spp (8 s at 16 spp) that is 10 s.
        let (spp, seconds) = projected_reach(&spp_err, (16, 8.0), 0.015).unwrap();
        assert!((spp - 20.0).abs() < 1e-9 && (seconds - 10.0).abs() < 1e-9, "{spp} {seconds}");
        // A target at or below the floor, a flat curve or bad inputs: no projection.
        assert_eq!(projected_reach(&spp_err, (16, 8.0), 0.01), None);
        assert_eq!(projected_reach(&spp_err, (16, 8.0), 0.005), None);
        assert_eq!(projected_reach(&[(1, 0.02), (2, 0.02)], (2, 1.0), 0.03), None);
        assert_eq!(projected_reach(&spp_err, (16, 8.0), f64::NAN), None);
        assert_eq!(projected_reach(&[], (16, 8.0), 0.015), None);
    }
}
