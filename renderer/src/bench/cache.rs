//! The bench's render cache: where each render is kept, keyed by everything that changes its
//! pixels or its time, and how a cached render is read back.
//!
//! Invariant: a render counts as done once its EXR exists (its row JSON is written first, each
//! file to a temporary name and renamed), so an interrupted write is never taken for a result.

use super::config::{BenchConfig, BenchMethod};
use super::summary::Row;
use crate::output;
use crate::spec::SceneSpec;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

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
pub fn ground_truth_path(c: &BenchConfig, name: &str, spec: &SceneSpec) -> PathBuf {
    let hash = fnv1a(format!("{spec:?}").as_bytes());
    let safe = file_safe(name);
    c.output.join("cache").join(format!(
        "gt-{safe}-{hash:016x}-{}x{}-spp{}-seed{}-depth{}.exr",
        c.width, c.height, c.gt_spp, c.gt_seed, c.max_depth
    ))
}

/// The cache files (row JSON, image EXR) of one method render for `c` and scene `spec`.
pub fn render_cache_paths(c: &BenchConfig, name: &str, spec: &SceneSpec, m: BenchMethod, spp: u32) -> (PathBuf, PathBuf) {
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
pub(super) fn cached_render(c: &BenchConfig, json: &Path, exr: &Path, need_pixels: bool) -> Result<Option<(Row, Option<Vec<bcsdf::Rgb>>)>> {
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
pub fn total_tiles(c: &BenchConfig, name: &str, spec: &SceneSpec) -> u64 {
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

