//! # renderer — the reference fur path tracer
//!
//! Full strand geometry (chains of round cone segments) in a binned-SAH BVH, path traced with
//! next-event estimation and MIS, shaded with the single-fiber fur BCSDF of the `bcsdf` crate
//! and Lambertian surfaces. Scenes are TOML files or built-ins; see `README.md` in this crate for
//! the scene format, the integrator conventions and the command line.
//!
//! Modules: [`spec`] (scene format and parser), [`scene`] (building, ray queries),
//! [`geometry`] (primitives), [`bvh`], [`render`] (integrator), [`output`] (PNG/EXR, compare),
//! [`builtins`].

// `!(x > 0.0)` is deliberate throughout: it is true for NaN as well; index loops over the three
// axes / four BVH lanes read clearer than zipped iterators.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop, clippy::collapsible_if)]

pub mod accel;
pub mod bench;
pub mod builtins;
pub mod bvh;
pub mod cache;
pub mod geometry;
pub mod lod;
pub mod output;
pub mod render;
pub mod scene;
pub mod spec;

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

pub use render::{render, Image, Settings};
pub use scene::Scene;
pub use spec::{parse, SceneSpec, SpecError};

/// Where a scene came from.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub spec: SceneSpec,
    pub name: String,
    pub base_dir: PathBuf,
}

/// Loads `arg`: a path to a TOML file if such a file exists or `arg` ends in `.toml`, else a
/// built-in name.
pub fn load(arg: &str) -> Result<Loaded> {
    let path = Path::new(arg);
    if path.exists() || arg.ends_with(".toml") {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scene file {arg}"))?;
        let spec = spec::parse(&text, arg)?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        return Ok(Loaded { spec, name, base_dir });
    }
    match builtins::builtin(arg) {
        Some(text) => {
            let spec = spec::parse(&text, &format!("builtin:{arg}"))?;
            Ok(Loaded { spec, name: arg.to_string(), base_dir: PathBuf::from(".") })
        }
        None => anyhow::bail!(
            "`{arg}` is neither a scene file nor a built-in scene; built-ins: {}",
            builtins::BUILTIN_NAMES.join(", ")
        ),
    }
}

/// Loads and builds in one step (convenience for tests and tools).
pub fn build(arg: &str) -> Result<Scene> {
    let l = load(arg)?;
    Ok(Scene::build(&l.spec, &l.name, &l.base_dir)?)
}

/// [`build`] with a choice of BVH builder.
pub fn build_with(arg: &str, kind: accel::BvhKind) -> Result<Scene> {
    let l = load(arg)?;
    Ok(Scene::build_with(&l.spec, &l.name, &l.base_dir, kind)?)
}

/// Statistics written next to every render.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Stats {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub seed: u64,
    pub threads: usize,
    pub exposure: f64,
    pub tonemap: output::ToneMap,
    pub wall_s: f64,
    pub scene_build_s: f64,
    pub bvh: accel::BvhKind,
    pub bvh_build_s: f64,
    pub render_s: f64,
    pub samples: u64,
    pub rays_traced: u64,
    pub rays_per_s: f64,
    pub average_bounces_per_path: f64,
    pub depth_limited_paths: u64,
    /// Fur method and group size K (absent for `reference`).
    pub method: lod::Method,
    pub group_size: Option<u32>,
    /// `lod`: the level-choice rule, its footprint fraction, and every asset's levels (built or
    /// not, width, build time, bytes).
    pub lod_rule: Option<lod::LodRule>,
    pub lod_fraction: Option<f64>,
    pub lod_levels: Option<Vec<scene::LevelReport>>,
    /// How the network was evaluated, and the tables of `cached`.
    pub inference: lod::InferenceMode,
    pub inference_tables: usize,
    pub inference_table_bytes: u64,
    pub inference_table_build_s: f64,
    /// Strands rendered (aggregated strands for `naive`/`aggregated`) and strands grown.
    pub strands: u64,
    pub source_strands: u64,
    /// Seconds spent grouping strands and building aggregated strands.
    pub lod_build_s: f64,
    /// `aggregated`: which network shaded the aggregates.
    pub model: Option<ModelInfo>,
    pub segments: u64,
    pub triangles: u64,
    pub spheres: u64,
    pub bvh_nodes: u64,
    pub bvh_bytes: u64,
    pub geometry_bytes: u64,
    pub bytes_per_segment: Option<f64>,
    pub interrupted: bool,
    pub tiles_done: u32,
    pub tiles_total: u32,
    pub counters: render::Counters,
    pub mean_radiance: [f64; 3],
}

/// The network behind `--method aggregated`, as recorded in the statistics JSON.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ModelInfo {
    /// `embedded` or the `--model` path.
    pub path: String,
    /// The weights' `training_data_source` metadata.
    pub training_data_source: String,
    /// Whether the weights' `note` marks them as a placeholder (no physical meaning).
    pub placeholder: bool,
}

/// Mean pixel value over rendered pixels.
pub fn mean_radiance(img: &Image) -> [f64; 3] {
    let mut s = [0.0; 3];
    let mut n = 0usize;
    for (p, d) in img.pixels.iter().zip(&img.done) {
        if *d {
            for c in 0..3 {
                s[c] += p.0[c];
            }
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    s.map(|v| v / n)
}
