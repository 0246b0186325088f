//! The bench's render cache: where each render is kept, keyed by everything that changes its
//! pixels or its time, and how a cached render is read back; and the stored ground truths (its
//! two halves and their average, with a key sidecar), in `cache/` and next to the report.
//!
//! Invariants: a render counts as done once its EXR exists (its row JSON is written first, each
//! file to a temporary name and renamed), so an interrupted write is never taken for a result. A
//! stored ground truth counts once its sidecar JSON exists (written last, the old one removed
//! first) and matches the run's [`GroundTruthKey`], its three EXRs are readable at the run's
//! size, and the average EXR is exactly the f32 average of the halves.

use super::config::{BenchConfig, BenchMethod};
use super::summary::Row;
use crate::output;
use crate::spec::SceneSpec;
use anyhow::{bail, Context, Result};
use bcsdf::Rgb;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A hash of the running executable: method renders are keyed by the code that made them, so a
/// rebuilt renderer (a changed grouping rule, say) re-renders instead of reusing stale images and
/// times. 0 when the executable cannot be read (the cache then keys by version only). Ground
/// truths are not keyed by it: they are the reference method's, reused across builds on purpose,
/// and keyed instead by the single-fiber model's fingerprint ([`GroundTruthKey::fiber_model`]).
fn build_identity() -> u64 {
    static ID: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *ID.get_or_init(|| std::env::current_exe().and_then(std::fs::read).map(|b| fnv1a(&b)).unwrap_or(0))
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

/// The hash of a scene description that keys its ground truth (FNV-1a of its `Debug` text).
pub fn scene_hash(spec: &SceneSpec) -> String {
    format!("{:016x}", fnv1a(format!("{spec:?}").as_bytes()))
}

/// The cache file of the ground truth (the average of its halves) for `c` and the scene
/// description `spec`; its halves and sidecar sit beside it ([`GroundTruthFiles::in_cache`]).
pub fn ground_truth_path(c: &BenchConfig, name: &str, spec: &SceneSpec) -> PathBuf {
    GroundTruthFiles::in_cache(c, name, spec).average
}

/// Everything that changes a ground truth's pixels: a stored one is reused only when its
/// sidecar's key equals the run's.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct GroundTruthKey {
    pub scene: String,
    /// [`scene_hash`] of the scene description.
    pub scene_hash: String,
    pub width: u32,
    pub height: u32,
    pub gt_spp: u32,
    pub gt_seed: u64,
    pub half_spp: u32,
    pub half_seeds: [u64; 2],
    pub max_depth: u32,
    /// [`bcsdf::fur::model_fingerprint`]: the single-fiber model the reference rendered with. A
    /// ground truth is reused across builds, but not across changes of the model's physics or
    /// tables (a sidecar from before this field reads as "" and is re-rendered).
    #[serde(default)]
    pub fiber_model: String,
}

impl GroundTruthKey {
    pub fn of(c: &BenchConfig, name: &str, spec: &SceneSpec) -> Self {
        GroundTruthKey {
            scene: name.to_string(),
            scene_hash: scene_hash(spec),
            width: c.width,
            height: c.height,
            gt_spp: c.gt_spp,
            gt_seed: c.gt_seed,
            half_spp: c.gt_half_spp(),
            half_seeds: c.gt_half_seeds(),
            max_depth: c.max_depth,
            fiber_model: bcsdf::fur::model_fingerprint().to_string(),
        }
    }
}

/// A stored ground truth's sidecar (`ground-truth.json`): its key and what it cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthSidecar {
    pub key: GroundTruthKey,
    /// Render seconds of both halves together, and of each.
    pub render_s: f64,
    pub half_render_s: [f64; 2],
    /// [`super::stats::ground_truth_noise`] of the halves.
    pub noise: f64,
}

/// The fields in which `stored` differs from `wanted`, as "field stored ≠ wanted, …".
fn key_differences(stored: &GroundTruthKey, wanted: &GroundTruthKey) -> String {
    let (a, b) = (serde_json::to_value(stored).unwrap_or_default(), serde_json::to_value(wanted).unwrap_or_default());
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else { return String::new() };
    a.iter().filter(|(k, v)| b.get(*k) != Some(v)).map(|(k, v)| format!("{k} {v} ≠ {}", b.get(k).unwrap_or(&serde_json::Value::Null))).collect::<Vec<_>>().join(", ")
}

/// Where one stored ground truth lives: the average, its two halves and the sidecar.
#[derive(Clone, Debug)]
pub struct GroundTruthFiles {
    pub average: PathBuf,
    pub halves: [PathBuf; 2],
    pub sidecar: PathBuf,
}

/// A ground truth as the bench compares with it (every value as stored, f32).
pub(super) struct GroundTruthImages {
    pub average: Vec<Rgb>,
    pub halves: [Vec<Rgb>; 2],
}

impl GroundTruthFiles {
    fn with_stem(dir: &Path, stem: &str) -> Self {
        GroundTruthFiles {
            average: dir.join(format!("{stem}.exr")),
            halves: [dir.join(format!("{stem}-a.exr")), dir.join(format!("{stem}-b.exr"))],
            sidecar: dir.join(format!("{stem}.json")),
        }
    }

    /// In `OUTPUT/cache/`, one set per key (the file names carry it).
    pub fn in_cache(c: &BenchConfig, name: &str, spec: &SceneSpec) -> Self {
        let stem = format!(
            "gt2-{}-{}-{}x{}-spp{}-seed{}-depth{}",
            file_safe(name),
            scene_hash(spec),
            c.width,
            c.height,
            c.gt_spp,
            c.gt_seed,
            c.max_depth
        );
        Self::with_stem(&c.output.join("cache"), &stem)
    }

    /// Next to the report: `OUTPUT/ground-truth.exr`, `ground-truth-a.exr`, `ground-truth-b.exr`
    /// and `ground-truth.json` (the copy a committed report keeps).
    pub fn in_report(c: &BenchConfig) -> Self {
        Self::with_stem(&c.output, "ground-truth")
    }

    /// The sidecar, if it parses and its key is `key`; otherwise why not.
    pub fn sidecar_matching(&self, key: &GroundTruthKey) -> std::result::Result<GroundTruthSidecar, String> {
        let text = std::fs::read_to_string(&self.sidecar).map_err(|_| format!("no {}", self.sidecar.display()))?;
        let side: GroundTruthSidecar = serde_json::from_str(&text).map_err(|e| format!("{} is malformed ({e})", self.sidecar.display()))?;
        if side.key != *key {
            return Err(format!("{} was rendered with other settings ({})", self.sidecar.display(), key_differences(&side.key, key)));
        }
        for p in std::iter::once(&self.average).chain(&self.halves) {
            if !p.exists() {
                return Err(format!("{} is missing", p.display()));
            }
        }
        Ok(side)
    }

    /// Reads the stored ground truth if its sidecar matches `key` and its images are whole;
    /// `Err(reason)` (for the log) when it cannot be reused.
    pub(super) fn load(&self, key: &GroundTruthKey) -> std::result::Result<(GroundTruthSidecar, GroundTruthImages), String> {
        let side = self.sidecar_matching(key)?;
        let read = |p: &Path| -> std::result::Result<Vec<Rgb>, String> {
            let (w, h, px) = output::read_exr(p).map_err(|e| format!("{e:#}"))?;
            if (w, h) != (key.width, key.height) {
                return Err(format!("{} is {w}x{h}, expected {}x{}", p.display(), key.width, key.height));
            }
            Ok(px)
        };
        let halves = [read(&self.halves[0])?, read(&self.halves[1])?];
        let average = read(&self.average)?;
        if average != average_of(&halves[0], &halves[1]) {
            return Err(format!("{} is not the average of its halves", self.average.display()));
        }
        Ok((side, GroundTruthImages { average, halves }))
    }

    /// Writes the set: the old sidecar removed first, the three EXRs, then the sidecar (each to
    /// a temporary name and renamed), so a set is never taken for whole while being replaced.
    pub(super) fn store(&self, c: &BenchConfig, side: &GroundTruthSidecar, img: &GroundTruthImages) -> Result<()> {
        if let Some(dir) = self.sidecar.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create folder {}", dir.display()))?;
        }
        match std::fs::remove_file(&self.sidecar) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e).with_context(|| format!("cannot remove {}", self.sidecar.display())),
            _ => {}
        }
        output::write_exr(&self.halves[0], c.width, c.height, &img.halves[0])?;
        output::write_exr(&self.halves[1], c.width, c.height, &img.halves[1])?;
        output::write_exr(&self.average, c.width, c.height, &img.average)?;
        output::write_text(&self.sidecar, &(serde_json::to_string_pretty(side)? + "\n"))
    }
}

/// `pixels` as the EXRs store them (f32), so a run compares the same values whether its images
/// were rendered now or read back.
pub(super) fn as_stored(pixels: &[Rgb]) -> Vec<Rgb> {
    pixels.iter().map(|p| Rgb(p.0.map(|v| if v.is_finite() { v as f32 as f64 } else { 0.0 }))).collect()
}

/// The ground truth from its halves: (a + b) / 2, as stored (f32).
pub(super) fn average_of(a: &[Rgb], b: &[Rgb]) -> Vec<Rgb> {
    let avg: Vec<Rgb> = a.iter().zip(b).map(|(p, q)| Rgb([0, 1, 2].map(|c| 0.5 * (p.0[c] + q.0[c])))).collect();
    as_stored(&avg)
}

/// Whether a whole ground truth for this run is stored (in the cache or next to the report), so
/// it need not be rendered. Checks the sidecars and that the files exist, not their pixels.
pub fn ground_truth_stored(c: &BenchConfig, name: &str, spec: &SceneSpec) -> bool {
    let key = GroundTruthKey::of(c, name, spec);
    !c.fresh && [GroundTruthFiles::in_cache(c, name, spec), GroundTruthFiles::in_report(c)].iter().any(|f| f.sidecar_matching(&key).is_ok())
}

/// The cache files (row JSON, image EXR) of one method render for `c` and scene `spec`.
pub fn render_cache_paths(c: &BenchConfig, name: &str, spec: &SceneSpec, m: BenchMethod, spp: u32) -> (PathBuf, PathBuf) {
    let meta = inference::default_model().metadata();
    // A fit table keys the renders by its content (a refilled table must not reuse them).
    let table = c.fit_table.as_ref().map(|p| std::fs::read(p).map(|b| fnv1a(&b)).unwrap_or(0));
    let key = format!(
        "{spec:?}|{}x{}|seed {}|depth {}|threads {}|group {}|fraction {}|bounce {}|{:?}|{table:?}|{meta:?}|{}|build {:016x}",
        c.width,
        c.height,
        c.seed,
        c.max_depth,
        c.threads,
        c.group_size,
        c.fraction,
        c.bounce_k,
        c.inference,
        env!("CARGO_PKG_VERSION"),
        build_identity()
    );
    let safe = file_safe(name);
    let stem = format!("run-{safe}-{:016x}-{}-spp{spp}", fnv1a(key.as_bytes()), m.name());
    let dir = c.output.join("cache");
    (dir.join(format!("{stem}.json")), dir.join(format!("{stem}.exr")))
}

/// A cached method render (its row and image), if complete (its EXR exists) and readable.
pub(super) fn cached_render(c: &BenchConfig, json: &Path, exr: &Path) -> Result<Option<(Row, Vec<Rgb>)>> {
    if c.fresh || !exr.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(json).with_context(|| format!("cached render {} has no readable row {}", exr.display(), json.display()))?;
    let mut row: Row = serde_json::from_str(&text).with_context(|| format!("cached row {} is malformed (delete it or use --fresh)", json.display()))?;
    row.resumed = true;
    let (w, h, px) = output::read_exr(exr)?;
    if (w, h) != (c.width, c.height) {
        bail!("cached render {} is {w}x{h}, expected {}x{}", exr.display(), c.width, c.height);
    }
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
pub fn total_tiles(c: &BenchConfig, name: &str, spec: &SceneSpec) -> u64 {
    let per = c.width.div_ceil(16) as u64 * c.height.div_ceil(16) as u64;
    // Both halves of the ground truth together count as one render's tiles (see `run`).
    let gt = !ground_truth_stored(c, name, spec) as u64;
    let mut renders = 0u64;
    for &m in &c.methods {
        for &spp in &c.spp {
            renders += (c.fresh || !render_cache_paths(c, name, spec, m, spp).1.exists()) as u64;
        }
    }
    per * (renders + gt)
}

