//! The built scene: what a ray can meet and what it is made of. The build lives in `build.rs`,
//! the ray queries in `query.rs`, the rules of a straight line through aggregates in `line.rs`,
//! the shadow rays' walk through them in `transmittance.rs`.
//!
//! Primitive ids: the BVH numbers fur segments first, then triangles, then spheres; infinite
//! planes live outside it from [`PLANE_BASE`] on. Invariant: a built scene has at least one light
//! and fewer than [`PLANE_BASE`] primitives.

mod build;
mod line;
mod query;
mod transmittance;

pub use line::{Crossing, Line, LineStops, PassedWalls};

use crate::accel::Accel;
use crate::camera::Camera;
use crate::geometry::{Plane, Sphere, Triangle};
use crate::light::LightSet;
use crate::lod::{self, LodError, LodOptions};
use crate::material::Material;
use crate::network::Network;
use crate::strands::Strands;
use bcsdf::Vec3;

/// One fur asset: a contiguous range of strands sharing a material. (`first_segment` counts
/// segments in generation order; after the BVH build segments are stored in leaf order.)
#[derive(Clone, Debug)]
pub struct FurAsset {
    pub first_segment: u32,
    pub first_strand: u32,
    pub strands: u32,
    pub segments: u32,
    pub material: u32,
    /// The clump of each grown strand (before aggregation), when the asset is clumped: what
    /// the grouping follows.
    pub clumps: Option<Vec<u32>>,
}

/// What the integrator needs at an intersection.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub p: Vec3,
    /// Surfaces: geometric normal (unit, not flipped). Fibers: the fiber tangent.
    pub n: Vec3,
    pub kind: HitKind,
    pub material: u32,
    /// Fibers: the azimuthal offset h ∈ [−1, 1] of the hit (see [`crate::geometry::FiberHit`]);
    /// 0 on surfaces. The far-field BCSDF integrates over h and does not use it.
    pub h: f64,
    /// Primitive id (BVH id space, or `PLANE_BASE + i` for infinite planes).
    pub prim: u32,
    /// `lod`: the level of the fur hit (0 otherwise).
    pub level: u8,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HitKind {
    Surface,
    Fiber { strand: u32, radius: f32 },
    /// An emitting sphere; the index is into the scene's lights.
    Light(u32),
}

/// Infinite planes live outside the BVH; their primitive ids start here.
fn reach_text(reach: f64) -> String {
    if reach.is_finite() { format!("the geometry reaches {reach:e} m from the origin") } else { "the geometry has coordinates that overflow or are NaN".into() }
}

/// Largest coordinate (m) any primitive of the BVH may reach: the builders work in f32 and bin
/// centroids over the scene's extent, which must stay finite with room to spare.
pub const MAX_COORDINATE: f64 = 1e9;

pub const PLANE_BASE: u32 = u32::MAX - 65_536;
/// No primitive to skip.
pub const NO_PRIM: u32 = u32::MAX;

/// What a spawned ray must ignore so it does not re-hit the surface it leaves.
#[derive(Clone, Copy, Debug)]
pub struct Skip {
    pub prim: u32,
    /// For fiber origins: hits on the same strand closer than `strand_t` are ignored (they are the
    /// fiber itself at a joint of two segments; the far-field BCSDF already accounts for the
    /// passage through the fiber).
    pub strand: u32,
    pub strand_t: f64,
}

impl Skip {
    pub const NONE: Skip = Skip { prim: NO_PRIM, strand: NO_PRIM, strand_t: 0.0 };
}

/// What building the scene cost, in seconds.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct BuildTimings {
    /// Growing the fur (guides, clumps and both populations).
    pub groom_s: f64,
    /// Every BVH (the scene's and the LoD levels').
    pub bvh_s: f64,
    /// Grouping strands and building aggregated strands.
    pub lod_s: f64,
}

/// Triangles (meshes and sized planes), spheres and infinite planes, each with its material.
#[derive(Debug, Default)]
pub struct Surfaces {
    pub triangles: Vec<Triangle>,
    pub tri_material: Vec<u32>,
    pub spheres: Vec<Sphere>,
    pub sphere_material: Vec<u32>,
    pub planes: Vec<(Plane, u32)>,
}

#[derive(Debug)]
pub struct Scene {
    name: String,
    camera: Camera,
    strands: Strands,
    surfaces: Surfaces,
    fur: Vec<FurAsset>,
    materials: Vec<Material>,
    lights: LightSet,
    bvh: Accel,
    /// Strands rendered (aggregated strands for `naive`/`aggregated`, every built level's for
    /// `lod`) and strands the fur assets grow before aggregation.
    strand_count: u64,
    source_strands: u64,
    /// Scene scale for ray epsilons.
    scale: f64,
    lod: LodOptions,
    levels: lod::Hierarchy,
    network: Network,
    timings: BuildTimings,
}

/// Scene-construction errors beyond the file format.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("field `fur[{index}].on`: no surface named `{name}` (named surfaces: {known})")]
    UnknownSurface { index: usize, name: String, known: String },
    #[error("field `fur[{index}].on`: surface `{name}` is an infinite plane; give it a `size` to grow fur on it")]
    InfinitePlane { index: usize, name: String },
    #[error("field `{field}`: duplicate surface name `{name}`")]
    DuplicateName { field: String, name: String },
    #[error("field `fur[{index}]`: {message}")]
    Groom { index: usize, message: String },
    #[error("field `mesh[{index}].obj`: {message}")]
    Obj { index: usize, message: String },
    #[error("the scene has {0} primitives; at most {max} are supported", max = PLANE_BASE)]
    TooLarge(u64),
    #[error("the scene has no light: add an `environment`, a `[[directional]]` or a `[[sphere_light]]`")]
    NoLight,
    /// Geometry beyond ±[`MAX_COORDINATE`] (or not finite), which the BVH builders cannot bin.
    #[error("field `{field}`: {}, beyond the supported ±{max:e} m (check {fields})", reach_text(*reach), max = MAX_COORDINATE)]
    OutOfRange { field: String, reach: f64, fields: &'static str },
    #[error(transparent)]
    Lod(#[from] LodError),
    #[error("cannot tabulate the network: {0}")]
    Inference(#[from] inference::InferenceError),
}

impl Scene {
    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn camera(&self) -> &Camera {
        &self.camera
    }
    pub fn strands(&self) -> &Strands {
        &self.strands
    }
    pub fn surfaces(&self) -> &Surfaces {
        &self.surfaces
    }
    pub fn fur(&self) -> &[FurAsset] {
        &self.fur
    }
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }
    pub fn lights(&self) -> &LightSet {
        &self.lights
    }
    pub fn bvh(&self) -> &Accel {
        &self.bvh
    }
    pub fn strand_count(&self) -> u64 {
        self.strand_count
    }
    pub fn source_strands(&self) -> u64 {
        self.source_strands
    }
    pub fn scale(&self) -> f64 {
        self.scale
    }
    pub fn lod(&self) -> &LodOptions {
        &self.lod
    }
    pub fn levels(&self) -> &lod::Hierarchy {
        &self.levels
    }
    pub fn network(&self) -> &Network {
        &self.network
    }
    pub fn timings(&self) -> BuildTimings {
        self.timings
    }

    /// Replaces the network the aggregated BCSDF reads and, for `--inference cached`,
    /// tabulates it for every (material, N > 1) of the scene's strands.
    /// Shades every aggregated hit from the fits of `table` (no network; `--inference
    /// table:FILE`). Fails with the (fiber, N) pairs of this scene that `table` lacks, as a request
    /// for `simulator fit-table`.
    pub fn set_fit_table(&mut self, table: &bcsdf::fit_table::FitTable) -> Result<(), bcsdf::fit_table::FitRequest> {
        if !self.lod.method.uses_network() {
            return Ok(());
        }
        let pairs = fur_pairs(&self.fur, &self.strands);
        self.network = Network::from_fit_table(self.network.model_arc(), table, &self.materials, pairs)?;
        self.lod.inference = lod::InferenceMode::Table;
        Ok(())
    }

    pub fn set_model(&mut self, model: std::sync::Arc<inference::Mlp>) -> Result<(), inference::InferenceError> {
        self.network = network_for(model, &self.lod, &self.fur, &self.strands, &self.materials)?;
        Ok(())
    }

    /// Bytes of strand geometry plus every BVH.
    pub fn geometry_bytes(&self) -> usize {
        self.strands.bytes() + self.surfaces.triangles.len() * std::mem::size_of::<Triangle>() + self.bvh.bytes() + self.levels.bvh_bytes()
    }

    /// Fibers N of a strand and the density ρ of a segment (1, 1 for single fibers).
    #[inline]
    pub fn aggregate_of(&self, strand: u32, prim: u32) -> (u32, f64) {
        self.strands.aggregate_of(strand, prim)
    }

    /// The direct transmission A_d(N, ρ) of segment `prim` (0 for single fibers).
    pub fn direct_of(&self, prim: u32) -> f64 {
        self.strands.a_d(prim)
    }

    /// The material of a strand (fur assets are contiguous strand ranges).
    fn fur_material(&self, strand: u32) -> u32 {
        self.fur[self.fur_asset(strand)].material
    }

    /// The fur asset a strand belongs to.
    fn fur_asset(&self, strand: u32) -> usize {
        self.fur.partition_point(|a| a.first_strand <= strand).saturating_sub(1)
    }
}

/// `model` evaluated as `lod` says (inline for methods without the network), tabulated for
/// `cached` over every (material, N) of the fur's strands.
fn network_for(model: std::sync::Arc<inference::Mlp>, lod: &LodOptions, fur: &[FurAsset], strands: &Strands, materials: &[Material]) -> Result<Network, inference::InferenceError> {
    let mode = if lod.method.uses_network() { lod.inference } else { lod::InferenceMode::Inline };
    Network::new(model, mode, materials, fur_pairs(fur, strands))
}

/// Every (material, N) of the fur's strands.
fn fur_pairs(fur: &[FurAsset], strands: &Strands) -> Vec<(u32, u32)> {
    fur.iter()
        .flat_map(|a| (a.first_strand..a.first_strand + a.strands).filter_map(|s| strands.strand_n.get(s as usize).map(|&n| (a.material, n))))
        .collect()
}
