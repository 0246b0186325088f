//! # renderer — the reference fur path tracer
//!
//! Full strand geometry (chains of round cone segments) in a binned-SAH BVH, path traced with
//! next-event estimation and MIS, shaded with the single-fiber fur BCSDF of the `bcsdf` crate
//! and Lambertian surfaces. Scenes are TOML files or built-ins; see `README.md` in this crate for
//! the scene format, the integrator conventions and the command line.
//!
//! Modules, in the order a render uses them: [`spec`] (scene format and parser) and
//! [`builtins`]; [`groom`] (growing strands), [`obj`], [`material`], [`light`], [`camera`];
//! [`lod`] (aggregated strands, levels, the per-ray choice); [`strands`], [`geometry`]
//! (primitives), [`accel`] (BVHs); [`scene`] (the build and the ray queries); [`network`] (the
//! model behind aggregated hits); [`integrator`] (paths, BSDFs, lights); [`output`] (PNG/EXR,
//! compare); [`bench`] (run time against error).

// `!(x > 0.0)` is deliberate throughout: it is true for NaN as well; index loops over the three
// axes / four BVH lanes read clearer than zipped iterators.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop, clippy::collapsible_if)]

pub mod accel;
pub mod bench;
pub mod builtins;
pub mod camera;
pub mod geometry;
pub mod groom;
pub mod integrator;
pub mod light;
pub mod load;
pub mod lod;
pub mod material;
pub mod network;
pub mod obj;
pub mod output;
pub mod scene;
pub mod spec;
pub mod strands;


pub use integrator::{render, Image, Settings};
pub use load::{build, build_with, load, Loaded};
pub use network::ModelInfo;
pub use scene::Scene;
pub use spec::{parse, SceneSpec, SpecError};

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
    /// Over the paths whose camera ray meets fur first.
    pub fur_bounces_per_path: f64,
    pub depth_limited_paths: u64,
    /// Fur method and group size K (absent for `reference`).
    pub method: lod::Method,
    pub group_size: Option<u32>,
    /// `lod`: the level-choice rule, its footprint fraction, and every asset's levels (built or
    /// not, width, build time, bytes).
    pub lod_rule: Option<lod::LodRule>,
    pub lod_fraction: Option<f64>,
    pub lod_levels: Option<Vec<lod::LevelReport>>,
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
    /// Growing the fur.
    pub groom_s: f64,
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
    pub counters: integrator::Counters,
    pub mean_radiance: [f64; 3],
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
