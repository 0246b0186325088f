//! The built scene: geometry, materials, lights, the BVH, and ray queries.

use crate::accel::{Accel, BvhKind};
use crate::bvh::BuildRef;
use crate::geometry::{v3, Plane, Ray, Segment, Sphere, Triangle};
use crate::lod::{LodError, LodOptions, LodRule, Method};
use crate::spec::{EnvSpec, SceneSpec};
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, FurBcsdf, Rgb, Vec3};
use std::path::Path;
use std::time::Instant;

/// A surface or fiber material.
#[derive(Clone, Debug)]
pub enum Material {
    Lambert(Rgb),
    Fur(Box<FurBcsdf>),
}

/// Emitters. Directional lights and the environment are infinitely far.
#[derive(Clone, Debug)]
pub enum Light {
    Directional { to_light: Vec3, irradiance: Rgb },
    Sphere { sphere: Sphere, radiance: Rgb },
    Environment,
}

#[derive(Clone, Debug)]
pub enum Environment {
    Uniform(Rgb),
    Gradient { top: Rgb, bottom: Rgb, up: Vec3 },
}

impl Environment {
    pub fn radiance(&self, d: Vec3) -> Rgb {
        match self {
            Environment::Uniform(c) => *c,
            Environment::Gradient { top, bottom, up } => {
                let t = (0.5 * (d.dot(*up) + 1.0)).clamp(0.0, 1.0);
                *bottom * (1.0 - t) + *top * t
            }
        }
    }
    pub fn is_black(&self) -> bool {
        match self {
            Environment::Uniform(c) => c.is_black(),
            Environment::Gradient { top, bottom, .. } => top.is_black() && bottom.is_black(),
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub from: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    /// tan(fov/2).
    pub tan_half: f64,
}

impl Camera {
    pub fn new(from: Vec3, to: Vec3, up: Vec3, fov_deg: f64) -> Self {
        let forward = (to - from).normalized();
        let right = forward.cross(up).normalized();
        let up = right.cross(forward);
        Self { from, forward, right, up, tan_half: (fov_deg.to_radians() * 0.5).tan() }
    }
    /// Ray through film position (sx, sy) ∈ [0,1]² (y down), for an image of `aspect` = w / h.
    pub fn ray(&self, sx: f64, sy: f64, aspect: f64) -> Ray {
        let x = (2.0 * sx - 1.0) * self.tan_half * aspect;
        let y = (1.0 - 2.0 * sy) * self.tan_half;
        Ray::new(self.from, (self.forward + self.right * x + self.up * y).normalized())
    }
}

/// One fur asset: a contiguous range of strands sharing a material. (`first_segment` counts
/// segments in generation order; after the BVH build segments are stored in leaf order.)
#[derive(Clone, Debug)]
pub struct FurAsset {
    pub first_segment: u32,
    pub first_strand: u32,
    pub strands: u32,
    pub segments: u32,
    pub material: u32,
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
    /// Aggregated strands: the fraction of a full crossing the ray makes through the strand from
    /// here — 1 when it enters, ℓ/ℓ̄ ∈ [0, 1] when it started inside and leaves through this hit
    /// (ℓ = the distance from its origin, ℓ̄ = the mean chord of a crossing at its inclination;
    /// see [`crate::lod`], "Rays that start inside an aggregate"). 1 for everything else.
    pub crossing: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HitKind {
    Surface,
    Fiber { strand: u32, radius: f32 },
    /// An emitting sphere; the index is into `Scene::lights`.
    Light(u32),
}

/// Infinite planes live outside the BVH; their primitive ids start here.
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

/// One level of a fur asset's LoD hierarchy ([`crate::lod`]).
#[derive(Debug)]
pub struct LodLevel {
    /// Strands per aggregate (1: the strands themselves).
    pub k: u32,
    /// Whether a ray can select it (else it has no segments and no BVH).
    pub built: bool,
    /// Median strand diameter (2 max(r0, r1)) of its segments.
    pub width: f64,
    /// Its global segment and strand ranges (empty when not built).
    pub first_segment: u32,
    pub segments: u32,
    pub first_strand: u32,
    pub strands: u32,
    /// Strands it would have (also when not built).
    pub aggregated_strands: u32,
    pub bvh: Option<Accel>,
    /// Seconds grouping + aggregating (0 for level 0) and building its BVH.
    pub aggregate_s: f64,
    pub bvh_build_s: f64,
}

impl LodLevel {
    /// Segments (32 B) + strand ids (4 B) + ρ (4 B) per segment, N (4 B) per strand, BVH.
    pub fn bytes(&self) -> usize {
        self.segments as usize * (std::mem::size_of::<Segment>() + 8) + self.strands as usize * 4 + self.bvh.as_ref().map_or(0, |b| b.bytes())
    }
}

/// One row of [`Scene::level_report`].
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct LevelReport {
    pub asset: u32,
    pub level: u32,
    pub k: u32,
    pub built: bool,
    /// Median strand diameter of the level (scene units).
    pub width: f64,
    /// Strands of the level (also when not built); segments stored (0 when not built).
    pub strands: u32,
    pub segments: u32,
    pub aggregate_s: f64,
    pub bvh_build_s: f64,
    /// Segments, strand ids, ρ, N and BVH of the level (its share of the scene's BVH is not
    /// counted when it is the asset's only built level).
    pub bytes: u64,
    /// Whether its segments are in the scene's BVH (the asset's only built level).
    pub in_scene_bvh: bool,
}

/// The levels of one fur asset.
#[derive(Debug)]
pub struct AssetLevels {
    pub levels: Vec<LodLevel>,
    /// `levels[l].width`, for the level choice.
    pub widths: Vec<f64>,
    /// Morton rank of each level-0 strand (asset-local index).
    pub rank: Vec<u32>,
    /// Bounds of all its levels (built or not).
    pub lo: Vec3,
    pub hi: Vec3,
    /// The only built level, when just one is: its segments then live in the scene's BVH (one
    /// traversal per ray instead of one per asset; nothing to choose).
    pub single_level: Option<u8>,
    /// The built level that stands in for each level: itself when built, else the next coarser
    /// built one (else the coarsest built). Rays only choose built levels (pruning), but a ray
    /// that does not start from the camera's path (e.g. `bench-bvh`'s secondary rays) or a
    /// footprint rounded just below its bound must still see the fur.
    pub built_for: Vec<u8>,
}

/// The part of a path's state the `lod` level choice reads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ConeState {
    /// Distance travelled from the camera to the current ray's origin.
    pub path_len: f64,
    /// Lowest level the ray may use (never decreases along a path).
    pub floor: u8,
}

#[derive(Debug)]
pub struct Scene {
    pub name: String,
    pub camera: Camera,
    pub segments: Vec<Segment>,
    pub seg_strand: Vec<u32>,
    pub triangles: Vec<Triangle>,
    pub tri_material: Vec<u32>,
    pub spheres: Vec<Sphere>,
    pub sphere_material: Vec<u32>,
    pub planes: Vec<(Plane, u32)>,
    pub fur: Vec<FurAsset>,
    pub materials: Vec<Material>,
    pub lights: Vec<Light>,
    /// Probability of choosing each light for next-event estimation (see [`light_selection`]).
    pub light_prob: Vec<f64>,
    /// Cumulative `light_prob`, for sampling.
    pub light_cdf: Vec<f64>,
    /// Index of [`Light::Environment`] in `lights`, if any.
    pub env_light: Option<usize>,
    pub environment: Option<Environment>,
    pub bvh: Accel,
    pub bvh_build_s: f64,
    pub strands: u64,
    /// Scene scale for ray epsilons.
    pub scale: f64,
    /// How fur is rendered and the group size (see [`crate::lod`]).
    pub lod: LodOptions,
    /// Strands the fur assets grow before aggregation (= `strands` for `reference`).
    pub source_strands: u64,
    /// Density ρ per segment (BVH order); empty for `reference` (every fiber is single).
    pub seg_rho: Vec<f32>,
    /// Fibers N per strand; empty for `reference`.
    pub strand_n: Vec<u32>,
    /// Seconds spent grouping and building aggregated strands.
    pub lod_build_s: f64,
    /// `lod`: the levels per fur asset (empty otherwise), the pixel spread angle α, the cap D
    /// of the path length in the footprint, and the bounce rule's floor level.
    pub lod_assets: Vec<AssetLevels>,
    pub lod_spread: f64,
    pub lod_max_distance: f64,
    pub lod_bounce_floor: Option<u8>,
    /// Inference tables for `--inference cached` (empty for inline).
    pub inference_tables: crate::cache::Tables,
    /// The network that `aggregated` evaluates (the embedded default unless replaced, e.g. by
    /// `renderer render --model`).
    pub model: &'static inference::Mlp,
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
    #[error("field `mesh[{index}].obj`: {message}")]
    Obj { index: usize, message: String },
    #[error("the scene has {0} primitives; at most {max} are supported", max = PLANE_BASE)]
    TooLarge(u64),
    #[error("the scene has no light: add an `environment`, a `[[directional]]` or a `[[sphere_light]]`")]
    NoLight,
    #[error(transparent)]
    Lod(#[from] LodError),
    #[error("cannot tabulate the network: {0}")]
    Inference(#[from] inference::InferenceError),
}

/// A surface fur can grow on.
enum GrowSurface {
    Sphere(Sphere),
    /// Triangles with cumulative areas.
    Triangles { tris: Vec<Triangle>, cdf: Vec<f64> },
}

impl GrowSurface {
    /// Root position and outward unit normal for two uniforms.
    fn sample(&self, u0: f64, u1: f64, u2: f64) -> (Vec3, Vec3) {
        match self {
            GrowSurface::Sphere(s) => {
                let z = 1.0 - 2.0 * u0;
                let r = (1.0 - z * z).max(0.0).sqrt();
                let phi = bcsdf::math::TAU * u1;
                let n = Vec3::new(r * phi.cos(), z, r * phi.sin());
                (s.center + n * s.radius, n)
            }
            GrowSurface::Triangles { tris, cdf } => {
                let total = *cdf.last().unwrap_or(&0.0);
                let target = u0 * total;
                let i = cdf.partition_point(|&c| c <= target).min(tris.len() - 1);
                let t = &tris[i];
                let (a, b, c) = (v3(t.v[0]), v3(t.v[1]), v3(t.v[2]));
                let su = u1.sqrt();
                let p = a * (1.0 - su) + b * (su * (1.0 - u2)) + c * (su * u2);
                (p, t.normal())
            }
        }
    }
}

fn vec(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// Two triangles for a square plane of edge `size`.
fn square(point: Vec3, normal: Vec3, size: f64) -> [Triangle; 2] {
    let (t, b) = normal.orthonormal_basis();
    let h = 0.5 * size;
    let c = |x: f64, y: f64| point + t * (x * h) + b * (y * h);
    // Wind counter-clockwise around `normal`.
    let (p00, p10, p11, p01) = (c(-1.0, -1.0), c(1.0, -1.0), c(1.0, 1.0), c(-1.0, 1.0));
    let mut tris = [Triangle::new(p00, p10, p11), Triangle::new(p00, p11, p01)];
    if tris[0].normal().dot(normal) < 0.0 {
        tris = [Triangle::new(p00, p11, p10), Triangle::new(p00, p01, p11)];
    }
    tris
}

/// Parses the `v` and `f` records of a Wavefront OBJ file.
pub fn load_obj(text: &str, scale: f64, translate: Vec3) -> Result<Vec<Triangle>, String> {
    let mut verts: Vec<Vec3> = Vec::new();
    let mut tris = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.take(3).map(|s| s.parse::<f64>()).collect::<Result<_, _>>().map_err(|e| format!("line {}: bad vertex: {e}", ln + 1))?;
                if c.len() != 3 || c.iter().any(|x| !x.is_finite()) {
                    return Err(format!("line {}: a vertex needs three finite coordinates", ln + 1));
                }
                verts.push(Vec3::new(c[0], c[1], c[2]) * scale + translate);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| format!("line {}: bad face index `{tok}`", ln + 1))?;
                    let n = verts.len() as i64;
                    let k = if i > 0 { i - 1 } else { n + i };
                    if i == 0 || k < 0 || k >= n {
                        return Err(format!("line {}: face index {i} out of range (1..={n})", ln + 1));
                    }
                    idx.push(k as usize);
                }
                if idx.len() < 3 {
                    return Err(format!("line {}: a face needs at least three vertices", ln + 1));
                }
                for j in 1..idx.len() - 1 {
                    let t = Triangle::new(verts[idx[0]], verts[idx[j]], verts[idx[j + 1]]);
                    if t.area() > 0.0 {
                        tris.push(t);
                    }
                }
            }
            _ => {}
        }
    }
    if tris.is_empty() {
        return Err("no triangles in the file".into());
    }
    Ok(tris)
}

/// Grows one strand: returns its vertices and radii.
#[allow(clippy::too_many_arguments)]
fn grow_strand(fs: &crate::spec::FurSpec, root: Vec3, n: Vec3, rng: &mut Rng, out: &mut Vec<Segment>) {
    let (t1, t2) = n.orthonormal_basis();
    // Initial direction: the normal, tilted at random by up to `randomness` × 90°.
    let tilt = fs.randomness * bcsdf::math::FRAC_PI_2 * rng.uniform().sqrt();
    let az = bcsdf::math::TAU * rng.uniform();
    let mut dir = (n * tilt.cos() + (t1 * az.cos() + t2 * az.sin()) * tilt.sin()).normalized();
    let length = fs.length * (1.0 - fs.length_jitter * rng.uniform());
    let nseg = fs.segments as usize;
    let step = length / nseg as f64;
    let (e1, e2) = dir.orthonormal_basis();
    let curl_phase = bcsdf::math::TAU * rng.uniform();
    let wave_phase = bcsdf::math::TAU * rng.uniform();
    let gravity = Vec3::new(0.0, -1.0, 0.0);
    let mut base = root;
    let mut prev = root;
    let r_root = fs.radius;
    let r_at = |s: f64| r_root * (1.0 - s * (1.0 - fs.taper));
    for k in 1..=nseg {
        let s = k as f64 / nseg as f64;
        // Droop bends the direction toward gravity a little at every step.
        if fs.droop != 0.0 {
            let bent = dir + gravity * (fs.droop / nseg as f64);
            // A strand pointing straight up with a large droop could cancel exactly: keep going.
            if bent.length() > 1e-9 {
                dir = bent.normalized();
            }
        }
        base += dir * step;
        let curl_angle = curl_phase + bcsdf::math::TAU * fs.curl_turns * s;
        let curl = (e1 * curl_angle.cos() + e2 * curl_angle.sin()) * (fs.curl_radius * s) - e1 * (curl_phase.cos() * fs.curl_radius * s) - e2 * (curl_phase.sin() * fs.curl_radius * s);
        let wave = e1 * (fs.wave_amplitude * s * (bcsdf::math::TAU * fs.wave_frequency * s + wave_phase).sin());
        let p = base + curl + wave;
        out.push(Segment::new(prev, r_at((k - 1) as f64 / nseg as f64), p, r_at(s)));
        prev = p;
    }
}

impl Scene {
    /// Builds a scene from its spec. `base_dir` resolves relative OBJ paths.
    pub fn build(spec: &SceneSpec, name: &str, base_dir: &Path) -> Result<Scene, BuildError> {
        Self::build_with(spec, name, base_dir, BvhKind::default())
    }

    /// [`Self::build`] with a choice of BVH builder.
    pub fn build_with(spec: &SceneSpec, name: &str, base_dir: &Path, kind: BvhKind) -> Result<Scene, BuildError> {
        Self::build_lod(spec, name, base_dir, kind, LodOptions::default())
    }

    /// [`Self::build_with`] with a rendering method: `naive` and `aggregated` replace every fur
    /// asset's strands by aggregated strands of about `lod.group_size` fibers ([`crate::lod`]).
    pub fn build_lod(spec: &SceneSpec, name: &str, base_dir: &Path, kind: BvhKind, lod: LodOptions) -> Result<Scene, BuildError> {
        lod.validate()?;
        let aggregate = lod.method != Method::Reference;
        let mut source_strands: u64 = 0;
        let mut lod_build_s = 0.0;
        let mut materials: Vec<Material> = Vec::new();
        let lambert = |materials: &mut Vec<Material>, c: Rgb| -> u32 {
            materials.push(Material::Lambert(c));
            (materials.len() - 1) as u32
        };
        let mut triangles = Vec::new();
        let mut tri_material = Vec::new();
        let mut spheres = Vec::new();
        let mut sphere_material = Vec::new();
        let mut planes = Vec::new();
        let mut named: Vec<(String, Option<GrowSurface>)> = Vec::new();
        let add_name = |named: &mut Vec<(String, Option<GrowSurface>)>, field: String, name: &Option<String>, s: Option<GrowSurface>| {
            if let Some(n) = name {
                if named.iter().any(|(m, _)| m == n) {
                    return Err(BuildError::DuplicateName { field, name: n.clone() });
                }
                named.push((n.clone(), s));
            }
            Ok(())
        };
        for (i, s) in spec.sphere.iter().enumerate() {
            let sph = Sphere { center: vec(s.center.0), radius: s.radius.0 };
            let m = lambert(&mut materials, s.albedo.0);
            spheres.push(sph);
            sphere_material.push(m);
            add_name(&mut named, format!("sphere[{i}].name"), &s.name, Some(GrowSurface::Sphere(sph)))?;
        }
        for (i, p) in spec.plane.iter().enumerate() {
            let normal = vec(p.normal.0).normalized();
            let point = vec(p.point.0);
            let m = lambert(&mut materials, p.albedo.0);
            match p.size {
                Some(size) => {
                    let tris = square(point, normal, size.0);
                    for t in tris {
                        triangles.push(t);
                        tri_material.push(m);
                    }
                    let cdf = vec![tris[0].area(), tris[0].area() + tris[1].area()];
                    add_name(&mut named, format!("plane[{i}].name"), &p.name, Some(GrowSurface::Triangles { tris: tris.to_vec(), cdf }))?;
                }
                None => {
                    planes.push((Plane { point, normal }, m));
                    add_name(&mut named, format!("plane[{i}].name"), &p.name, None)?;
                }
            }
        }
        for (i, ms) in spec.mesh.iter().enumerate() {
            let path = base_dir.join(&ms.obj);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| BuildError::Obj { index: i, message: format!("cannot read {}: {e}", path.display()) })?;
            let tris = load_obj(&text, ms.scale.0, vec(ms.translate.0))
                .map_err(|e| BuildError::Obj { index: i, message: format!("{}: {e}", path.display()) })?;
            let m = lambert(&mut materials, ms.albedo.0);
            let mut cdf = Vec::with_capacity(tris.len());
            let mut acc = 0.0;
            for t in &tris {
                acc += t.area();
                cdf.push(acc);
                triangles.push(*t);
                tri_material.push(m);
            }
            add_name(&mut named, format!("mesh[{i}].name"), &ms.name, Some(GrowSurface::Triangles { tris, cdf }))?;
        }

        // Fur.
        let mut out = StrandBuffers::default();
        let mut fur = Vec::new();
        let mut strands: u64 = 0;
        // Every asset's grown strands (segments, strand count, material), aggregated below.
        let mut grown: Vec<(Vec<Segment>, usize, u32)> = Vec::new();
        for (i, fs) in spec.fur.iter().enumerate() {
            let surf = match named.iter().find(|(n, _)| *n == fs.on) {
                None => {
                    let known: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
                    return Err(BuildError::UnknownSurface {
                        index: i,
                        name: fs.on.clone(),
                        known: if known.is_empty() { "none".into() } else { known.join(", ") },
                    });
                }
                Some((_, None)) => return Err(BuildError::InfinitePlane { index: i, name: fs.on.clone() }),
                Some((_, Some(s))) => s,
            };
            let material = push_fur_material(&mut materials, fs.material);
            // Generate strands in parallel chunks, deterministically (one stream per strand).
            let chunk = 4096usize;
            let count = fs.count as usize;
            let chunks: Vec<Vec<Segment>> = {
                use rayon::prelude::*;
                (0..count.div_ceil(chunk))
                    .into_par_iter()
                    .map(|c| {
                        let mut out = Vec::with_capacity(chunk * fs.segments as usize);
                        for s in c * chunk..((c + 1) * chunk).min(count) {
                            let mut rng = Rng::for_stream(fs.seed, s as u64);
                            let (p, n) = surf.sample(rng.uniform(), rng.uniform(), rng.uniform());
                            grow_strand(fs, p, n, &mut rng, &mut out);
                        }
                        out
                    })
                    .collect()
            };
            let asset: Vec<Segment> = chunks.into_iter().flatten().collect();
            grown.push((asset, fs.count as usize, material));
        }
        for b in &spec.block {
            let material = push_fur_material(&mut materials, b.material);
            let axis = vec(b.axis).normalized();
            let (e1, e2) = axis.orthonormal_basis();
            let center = vec(b.center);
            let mut rng = Rng::new(b.seed);
            let mut asset: Vec<Segment> = Vec::with_capacity((b.count * b.segments) as usize);
            for _ in 0..b.count {
                let x = (rng.uniform() - 0.5) * b.width;
                let y = (rng.uniform() - 0.5) * b.height;
                let start = center + e1 * x + e2 * y - axis * (0.5 * b.length);
                let step = b.length / b.segments as f64;
                for k in 0..b.segments {
                    let p0 = start + axis * (k as f64 * step);
                    let p1 = start + axis * ((k + 1) as f64 * step);
                    asset.push(Segment::new(p0, b.radius, p1, b.radius));
                }
            }
            grown.push((asset, b.count as usize, material));
        }
        let cam = &spec.camera;
        let camera = Camera::new(vec(cam.from), vec(cam.to), vec(cam.up), cam.fov);
        let lod_spread = 2.0 * camera.tan_half / lod.image_height.max(1) as f64;
        // D: the farthest corner of the grown fur's bounds from the camera.
        let mut lod_max_distance: f64 = 0.0;
        // The grown strands' bounds: for `lod` the scene's bounds (light selection centre, ray
        // epsilons) come from these, so they do not depend on which levels are built.
        let (mut grown_lo, mut grown_hi) = (Vec3::splat_f(f64::INFINITY), Vec3::splat_f(f64::NEG_INFINITY));
        for (asset, _, _) in &grown {
            let (mut lo, mut hi) = (Vec3::splat_f(f64::INFINITY), Vec3::splat_f(f64::NEG_INFINITY));
            for g in asset {
                let (a, b) = g.bounds();
                lo = lo.min(v3(a));
                hi = hi.max(v3(b));
            }
            grown_lo = grown_lo.min(lo);
            grown_hi = grown_hi.max(hi);
            if lo.is_finite() && hi.is_finite() {
                for c in 0..8 {
                    let corner = Vec3::new(if c & 1 == 0 { lo.x } else { hi.x }, if c & 2 == 0 { lo.y } else { hi.y }, if c & 4 == 0 { lo.z } else { hi.z });
                    lod_max_distance = lod_max_distance.max((corner - camera.from).length());
                }
            }
        }
        let bounce_k_level = crate::lod::LEVEL_GROUP_SIZES.iter().position(|&k| k == lod.bounce_k).unwrap_or(0);
        let lod_bounce_floor = (lod.method == Method::Lod && lod.rule == LodRule::Bounce).then_some(bounce_k_level as u8);
        let mut lod_assets: Vec<AssetLevels> = Vec::new();
        for (index, (asset, count, material)) in grown.into_iter().enumerate() {
            let first_segment = out.segments.len() as u32;
            let first_strand = strands as u32;
            let n = if lod.method == Method::Lod {
                let reach = (camera.from, lod_spread, lod_max_distance);
                let levels = add_asset_levels(&mut out, asset, count, first_strand, index, &lod, reach, lod_bounce_floor.map(|l| l as usize))?;
                let n = levels.levels.iter().map(|l| l.strands).sum();
                lod_build_s += levels.levels.iter().map(|l| l.aggregate_s).sum::<f64>();
                lod_assets.push(levels);
                n
            } else {
                add_asset(&mut out, asset, count, first_strand, aggregate.then_some(lod.group_size), index, &mut lod_build_s)?
            };
            source_strands += count as u64;
            strands += n as u64;
            fur.push(FurAsset { first_segment, first_strand, strands: n, segments: out.segments.len() as u32 - first_segment, material });
        }
        let StrandBuffers { mut segments, mut seg_strand, mut seg_rho, strand_n } = out;

        let total = segments.len() as u64 + triangles.len() as u64 + spheres.len() as u64;
        if total >= PLANE_BASE as u64 || strands >= NO_PRIM as u64 {
            return Err(BuildError::TooLarge(total));
        }

        // Lights.
        let mut lights = Vec::new();
        for d in &spec.directional {
            if !d.irradiance.0.is_black() {
                lights.push(Light::Directional { to_light: vec(d.direction.0).normalized(), irradiance: d.irradiance.0 });
            }
        }
        for s in &spec.sphere_light {
            lights.push(Light::Sphere { sphere: Sphere { center: vec(s.center.0), radius: s.radius.0 }, radiance: s.radiance.0 });
        }
        let environment = spec.environment.as_ref().map(|e| match e {
            EnvSpec::Uniform(c) => Environment::Uniform(*c),
            EnvSpec::Gradient { top, bottom, up } => Environment::Gradient { top: *top, bottom: *bottom, up: vec(*up).normalized() },
        });
        if let Some(env) = &environment {
            if !env.is_black() {
                lights.push(Light::Environment);
            }
        }
        if lights.is_empty() {
            return Err(BuildError::NoLight);
        }

        // BVH over segments, then triangles, then spheres.
        let t0 = Instant::now();
        let nseg = segments.len();
        let ntri = triangles.len();
        let refs: Vec<BuildRef> = {
            // `lod` levels have BVHs of their own; the scene's BVH then holds the surfaces only.
            let mut refs: Vec<BuildRef> = if lod.method == Method::Lod {
                // Assets with a single built level join the scene's BVH.
                lod_assets
                    .iter()
                    .filter_map(|a| a.single_level.map(|l| &a.levels[l as usize]))
                    .flat_map(|lev| segment_refs(&segments, lev.first_segment as usize..(lev.first_segment + lev.segments) as usize))
                    .collect()
            } else {
                segment_refs(&segments, 0..nseg)
            };
            refs.extend(triangles.iter().enumerate().map(|(i, t)| {
                let (min, max) = t.bounds();
                BuildRef { min, max, id: (nseg + i) as u32 }
            }));
            refs.extend(spheres.iter().enumerate().map(|(i, s)| {
                let (min, max) = s.bounds();
                BuildRef { min, max, id: (nseg + ntri + i) as u32 }
            }));
            refs
        };
        let mut lo = Vec3::splat_f(f64::INFINITY);
        let mut hi = Vec3::splat_f(f64::NEG_INFINITY);
        for r in &refs {
            lo = lo.min(v3(r.min));
            hi = hi.max(v3(r.max));
        }
        let mut bvh = Accel::build(refs, kind);
        if lod.method != Method::Lod {
            reorder_in_leaf_order(&mut bvh, 0..nseg, &mut segments, &mut seg_strand, &mut seg_rho);
        }
        for lev in lod_assets.iter().filter_map(|a| a.single_level.map(|l| &a.levels[l as usize])) {
            reorder_in_leaf_order(&mut bvh, lev.first_segment as usize..(lev.first_segment + lev.segments) as usize, &mut segments, &mut seg_strand, &mut seg_rho);
        }
        if !lod_assets.is_empty() {
            lo = lo.min(grown_lo);
            hi = hi.max(grown_hi);
        }
        for a in lod_assets.iter_mut().filter(|a| a.single_level.is_none()) {
            for lev in a.levels.iter_mut().filter(|l| l.built) {
                let tl = Instant::now();
                let range = lev.first_segment as usize..(lev.first_segment + lev.segments) as usize;
                let refs = segment_refs(&segments, range.clone());
                let mut b = Accel::build(refs, kind);
                reorder_in_leaf_order(&mut b, range, &mut segments, &mut seg_strand, &mut seg_rho);
                lev.bvh = Some(b);
                lev.bvh_build_s = tl.elapsed().as_secs_f64();
            }
        }
        let bvh_build_s = t0.elapsed().as_secs_f64();
        let centre = if lo.is_finite() && hi.is_finite() { (lo + hi) * 0.5 } else { vec(cam.to) };
        let light_prob = light_selection(&lights, environment.as_ref(), centre);
        let mut light_cdf = Vec::with_capacity(light_prob.len());
        let mut acc = 0.0;
        for p in &light_prob {
            acc += p;
            light_cdf.push(acc);
        }
        let env_light = lights.iter().position(|l| matches!(l, Light::Environment));
        let mut scale = vec(cam.from).abs().max_component().max(1e-3);
        if lo.is_finite() && hi.is_finite() {
            scale = scale.max(lo.abs().max_component()).max(hi.abs().max_component());
        }
        let mut scene = Scene {
            name: name.to_string(),
            camera,
            segments,
            seg_strand,
            triangles,
            tri_material,
            spheres,
            sphere_material,
            planes,
            fur,
            materials,
            lights,
            light_prob,
            light_cdf,
            env_light,
            environment,
            bvh,
            bvh_build_s,
            strands,
            scale,
            lod,
            source_strands,
            seg_rho,
            strand_n,
            lod_build_s,
            lod_assets,
            lod_spread,
            lod_max_distance,
            lod_bounce_floor,
            inference_tables: crate::cache::Tables::default(),
            model: inference::default_model(),
        };
        scene.set_model(inference::default_model())?;
        Ok(scene)
    }

    /// Sets the network the aggregated BCSDF reads and, for `--inference cached`, tabulates it
    /// for every (material, N > 1) of the scene's strands ([`crate::cache`]).
    pub fn set_model(&mut self, model: &'static inference::Mlp) -> Result<(), inference::InferenceError> {
        self.model = model;
        self.inference_tables = crate::cache::Tables::default();
        if self.lod.inference == crate::lod::InferenceMode::Cached && matches!(self.lod.method, Method::Aggregated | Method::Lod) {
            let pairs: Vec<(u32, u32)> = self
                .fur
                .iter()
                .flat_map(|a| (a.first_strand..a.first_strand + a.strands).filter_map(|s| self.strand_n.get(s as usize).map(|&n| (a.material, n))))
                .collect();
            self.inference_tables = crate::cache::Tables::build(model, &self.materials, pairs)?;
        }
        Ok(())
    }

    /// Per asset and level: what was built and what it cost (the `lod` statistics).
    pub fn level_report(&self) -> Vec<LevelReport> {
        let mut out = Vec::new();
        for (ai, a) in self.lod_assets.iter().enumerate() {
            for (l, lev) in a.levels.iter().enumerate() {
                out.push(LevelReport {
                    asset: ai as u32,
                    level: l as u32,
                    k: lev.k,
                    built: lev.built,
                    width: lev.width,
                    strands: lev.aggregated_strands,
                    segments: lev.segments,
                    aggregate_s: lev.aggregate_s,
                    bvh_build_s: lev.bvh_build_s,
                    bytes: lev.bytes() as u64,
                    in_scene_bvh: a.single_level == Some(l as u8),
                });
            }
        }
        out
    }

    /// Bytes of strand geometry plus the BVH.
    pub fn geometry_bytes(&self) -> usize {
        self.segments.len() * std::mem::size_of::<Segment>()
            + self.seg_strand.len() * 4
            + self.triangles.len() * std::mem::size_of::<Triangle>()
            + self.bvh.bytes()
            + self.seg_rho.len() * 4
            + self.strand_n.len() * 4
            + self.lod_assets.iter().flat_map(|a| &a.levels).filter_map(|l| l.bvh.as_ref()).map(|b| b.bytes()).sum::<usize>()
    }

    /// Fibers N of a strand and the density ρ of a segment (1, 1 for single fibers).
    #[inline]
    pub fn aggregate_of(&self, strand: u32, prim: u32) -> (u32, f64) {
        match (self.strand_n.get(strand as usize), self.seg_rho.get(prim as usize)) {
            (Some(&n), Some(&r)) => (n, r as f64),
            _ => (1, 1.0),
        }
    }

    /// The material of a strand (fur assets are contiguous strand ranges).
    fn fur_material(&self, strand: u32) -> u32 {
        let i = self.fur.partition_point(|a| a.first_strand <= strand).saturating_sub(1);
        self.fur[i].material
    }

    /// Tests primitive `id` (BVH id space).
    #[inline]
    pub fn test_prim(&self, id: u32, ray: &Ray, tmax: f64, skip: &Skip) -> Option<f64> {
        if id == skip.prim {
            return None;
        }
        let nseg = self.segments.len() as u32;
        let ntri = self.triangles.len() as u32;
        if id < nseg {
            let seg = &self.segments[id as usize];
            let h = seg.intersect(ray, 0.0, tmax)?;
            let strand = self.seg_strand[id as usize];
            if strand == skip.strand && h.t < skip.strand_t {
                return None;
            }
            Some(h.t)
        } else if id < nseg + ntri {
            self.triangles[(id - nseg) as usize].intersect(ray, 0.0, tmax)
        } else {
            self.spheres[(id - nseg - ntri) as usize].intersect(ray, 0.0, tmax)
        }
    }

    /// The level a ray with cone state `cone` uses for `asset` when it enters the asset's
    /// bounds at distance `t` (see [`crate::lod`], "Level choice").
    #[inline]
    pub fn level_for(&self, asset: &AssetLevels, cone: ConeState, t: f64) -> usize {
        let footprint = self.lod_spread * (cone.path_len + t.max(0.0)).min(self.lod_max_distance);
        let l = crate::lod::choose_level(&asset.widths, self.lod.fraction, footprint, cone.floor as usize);
        asset.built_for[l] as usize
    }

    /// The level of `asset` a ray with cone state `cone` traverses and that level's BVH, when
    /// the ray enters the asset's box before `tmax` and the level has a BVH.
    #[inline]
    fn level_bvh<'a>(&self, asset: &'a AssetLevels, ray: &Ray, cone: ConeState, tmax: f64) -> Option<(usize, &'a Accel)> {
        let (t0, _) = Self::slab(ray, asset.lo, asset.hi)?;
        if t0 >= tmax {
            return None;
        }
        let l = self.level_for(asset, cone, t0);
        asset.levels[l].bvh.as_ref().map(|b| (l, b))
    }

    /// The [`Skip`] for rays leaving the fiber of `hit`.
    pub fn fiber_skip(&self, hit: &Hit) -> Skip {
        let HitKind::Fiber { strand, radius } = hit.kind else {
            return Skip { prim: hit.prim, ..Skip::NONE };
        };
        Skip { prim: hit.prim, strand, strand_t: 4.0 * radius as f64 }
    }

    /// Closest hit with geometry or an emitting sphere (a camera ray's level choice for `lod`).
    pub fn intersect(&self, ray: &Ray, skip: &Skip) -> Option<Hit> {
        self.intersect_cone(ray, skip, ConeState::default())
    }

    /// Box entry and exit distances (None when the ray misses the box).
    #[inline]
    fn slab(ray: &Ray, lo: Vec3, hi: Vec3) -> Option<(f64, f64)> {
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for (o, d, l, h) in [(ray.o.x, ray.d.x, lo.x, hi.x), (ray.o.y, ray.d.y, lo.y, hi.y), (ray.o.z, ray.d.z, lo.z, hi.z)] {
            if d == 0.0 {
                if o < l || o > h {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / d;
            let (a, b) = ((l - o) * inv, (h - o) * inv);
            let (a, b) = if a < b { (a, b) } else { (b, a) };
            t0 = t0.max(a);
            t1 = t1.min(b);
        }
        (t0 <= t1 && t1 >= 0.0).then_some((t0, t1))
    }

    /// [`Self::intersect`] for a ray with cone state `cone` (the level choice of `lod`).
    pub fn intersect_cone(&self, ray: &Ray, skip: &Skip, cone: ConeState) -> Option<Hit> {
        let mut tmax = f64::INFINITY;
        let mut best = self.bvh.closest(ray, &mut tmax, |id, tm| self.test_prim(id, ray, tm, skip));
        let mut best_level = 0u8;
        if let Some(id) = best {
            // A fur hit in the scene's BVH belongs to an asset with one built level.
            if !self.lod_assets.is_empty() && (id as usize) < self.segments.len() {
                let ai = self.fur.partition_point(|a| a.first_strand <= self.seg_strand[id as usize]).saturating_sub(1);
                best_level = self.lod_assets[ai].single_level.unwrap_or(0);
            }
        }
        for a in self.lod_assets.iter().filter(|a| a.single_level.is_none()) {
            let Some((l, b)) = self.level_bvh(a, ray, cone, tmax) else { continue };
            if let Some(id) = b.closest(ray, &mut tmax, |id, tm| self.test_prim(id, ray, tm, skip)) {
                best = Some(id);
                best_level = l as u8;
            }
        }
        for (i, (pl, _)) in self.planes.iter().enumerate() {
            let id = PLANE_BASE + i as u32;
            if id == skip.prim {
                continue;
            }
            if let Some(t) = pl.intersect(ray, 0.0, tmax) {
                tmax = t;
                best = Some(id);
            }
        }
        let mut light_hit = None;
        for (i, l) in self.lights.iter().enumerate() {
            if let Light::Sphere { sphere, .. } = l {
                if let Some(t) = sphere.intersect(ray, 0.0, tmax) {
                    tmax = t;
                    light_hit = Some(i as u32);
                }
            }
        }
        let t = tmax;
        let p = ray.at(t);
        if let Some(li) = light_hit {
            let Light::Sphere { sphere, .. } = &self.lights[li as usize] else { unreachable!() };
            return Some(Hit { t, p, n: (p - sphere.center).normalized(), kind: HitKind::Light(li), material: 0, h: 0.0, prim: NO_PRIM, level: 0, crossing: 1.0 });
        }
        let id = best?;
        let nseg = self.segments.len() as u32;
        let ntri = self.triangles.len() as u32;
        if id >= PLANE_BASE {
            let (pl, m) = &self.planes[(id - PLANE_BASE) as usize];
            return Some(Hit { t, p, n: pl.normal, kind: HitKind::Surface, material: *m, h: 0.0, prim: id, level: 0, crossing: 1.0 });
        }
        if id < nseg {
            let seg = &self.segments[id as usize];
            // Re-run the exact test for the tangent (cheap: one primitive).
            let fh = seg.intersect(ray, 0.0, f64::INFINITY).filter(|h| (h.t - t).abs() <= 1e-9 * (1.0 + t));
            let tangent = fh.map_or_else(|| (v3(seg.p1) - v3(seg.p0)).normalized(), |h| h.tangent);
            let h = fh.map_or(0.0, |h| h.h);
            let strand = self.seg_strand[id as usize];
            let crossing = match fh {
                Some(f) if f.normal.dot(ray.d) > 0.0 && self.strand_n.get(strand as usize).is_some_and(|&n| n > 1) => {
                    let radius = seg.r0 as f64 + (seg.r1 as f64 - seg.r0 as f64) * f.v.clamp(0.0, 1.0);
                    crate::lod::exit_crossing(t, radius, ray.d.dot(f.tangent))
                }
                _ => 1.0,
            };
            return Some(Hit {
                t,
                p,
                n: tangent,
                kind: HitKind::Fiber { strand: self.seg_strand[id as usize], radius: seg.r0.max(seg.r1) },
                material: self.fur_material(self.seg_strand[id as usize]),
                h,
                prim: id,
                level: best_level,
                crossing,
            });
        }
        if id < nseg + ntri {
            let i = (id - nseg) as usize;
            return Some(Hit { t, p, n: self.triangles[i].normal(), kind: HitKind::Surface, material: self.tri_material[i], h: 0.0, prim: id, level: 0, crossing: 1.0 });
        }
        let i = (id - nseg - ntri) as usize;
        let s = &self.spheres[i];
        Some(Hit { t, p, n: (p - s.center).normalized(), kind: HitKind::Surface, material: self.sphere_material[i], h: 0.0, prim: id, level: 0, crossing: 1.0 })
    }

    /// Whether anything blocks the ray before `tmax` (emitting spheres do not block).
    pub fn occluded(&self, ray: &Ray, tmax: f64, skip: &Skip) -> bool {
        self.occluded_cone(ray, tmax, skip, ConeState::default())
    }

    /// [`Self::occluded`] for a ray with cone state `cone` (the level choice of `lod`).
    pub fn occluded_cone(&self, ray: &Ray, tmax: f64, skip: &Skip, cone: ConeState) -> bool {
        for (i, (pl, _)) in self.planes.iter().enumerate() {
            if PLANE_BASE + i as u32 != skip.prim && pl.intersect(ray, 0.0, tmax).is_some() {
                return true;
            }
        }
        if self.bvh.any(ray, tmax, |id| self.test_prim(id, ray, tmax, skip).is_some()) {
            return true;
        }
        for a in self.lod_assets.iter().filter(|a| a.single_level.is_none()) {
            let Some((_, b)) = self.level_bvh(a, ray, cone, tmax) else { continue };
            if b.any(ray, tmax, |id| self.test_prim(id, ray, tmax, skip).is_some()) {
                return true;
            }
        }
        false
    }
}

/// Light-selection probabilities for next-event estimation: 80 % in proportion to each light's
/// irradiance estimate at the centre of the scene's bounds (environment π·mean radiance,
/// directional its irradiance, sphere π·L·sin²α as seen from the centre) and 20 % uniform, so
/// no light is ever starved. Any positive probabilities keep the estimator unbiased; MIS uses
/// the same numbers.
pub fn light_selection(lights: &[Light], env: Option<&Environment>, centre: Vec3) -> Vec<f64> {
    let n = lights.len();
    if n == 0 {
        return Vec::new();
    }
    let w: Vec<f64> = lights
        .iter()
        .map(|l| match l {
            Light::Directional { irradiance, .. } => irradiance.mean(),
            Light::Environment => match env {
                Some(Environment::Uniform(c)) => bcsdf::math::PI * c.mean(),
                Some(Environment::Gradient { top, bottom, .. }) => bcsdf::math::PI * 0.5 * (top.mean() + bottom.mean()),
                None => 0.0,
            },
            Light::Sphere { sphere, radiance } => {
                let d2 = (sphere.center - centre).length_squared().max(sphere.radius * sphere.radius);
                bcsdf::math::PI * radiance.mean() * (sphere.radius * sphere.radius / d2).min(1.0)
            }
        })
        .map(|x| if x.is_finite() && x > 0.0 { x } else { 0.0 })
        .collect();
    let total: f64 = w.iter().sum();
    let uniform = 1.0 / n as f64;
    if !(total > 0.0) {
        return vec![uniform; n];
    }
    w.iter().map(|x| 0.8 * x / total + 0.2 * uniform).collect()
}

/// The scene's fur segments as they are built: the segments, each one's strand, and for
/// aggregated strands each segment's ρ and each strand's N (empty when nothing is aggregated).
#[derive(Default)]
struct StrandBuffers {
    segments: Vec<Segment>,
    seg_strand: Vec<u32>,
    seg_rho: Vec<f32>,
    strand_n: Vec<u32>,
}

impl StrandBuffers {
    /// Appends `strands` strands of equal segment count, stored one after the other, numbering
    /// them from `first_strand`.
    fn append(&mut self, segs: Vec<Segment>, strands: usize, first_strand: u32) {
        let per = segs.len() / strands.max(1);
        self.seg_strand.extend((0..segs.len()).map(|j| first_strand + (j / per.max(1)) as u32));
        self.segments.extend(segs);
    }

    /// [`Self::append`] for aggregated strands: with their per-segment ρ and per-strand N.
    fn append_aggregated(&mut self, segs: Vec<Segment>, rho: Vec<f32>, n: Vec<u32>, first_strand: u32) {
        self.append(segs, n.len(), first_strand);
        self.seg_rho.extend(rho);
        self.strand_n.extend(n);
    }
}

/// Appends one fur asset's strands (`count` strands stored one after the other): as they are, or
/// aggregated into groups of `group` ([`crate::lod::aggregate`]). Returns the strands appended.
fn add_asset(
    out: &mut StrandBuffers,
    asset: Vec<Segment>,
    count: usize,
    first_strand: u32,
    group: Option<u32>,
    index: usize,
    lod_s: &mut f64,
) -> Result<u32, BuildError> {
    if count == 0 {
        return Ok(0);
    }
    match group {
        None => {
            out.append(asset, count, first_strand);
            Ok(count as u32)
        }
        Some(k) => {
            let t = Instant::now();
            let a = crate::lod::aggregate(index, &asset, count, k as usize)?;
            let n = a.strand_n.len();
            out.append_aggregated(a.segments, a.seg_rho, a.strand_n, first_strand);
            *lod_s += t.elapsed().as_secs_f64();
            Ok(n as u32)
        }
    }
}

/// Appends one fur asset's LoD levels ([`crate::lod`]): level 0 is the strands as grown, the
/// others their aggregates; levels no ray can select get no segments. `reach` = (camera
/// position, spread angle α, footprint cap distance D): a ray meets the asset's box after a
/// path of at least the camera's distance d to the box (a path is never shorter than the
/// straight line), so its footprints lie in [α·min(d, D), α·D]. Level BVHs are built by the
/// caller.
#[allow(clippy::too_many_arguments)]
fn add_asset_levels(
    out: &mut StrandBuffers,
    asset: Vec<Segment>,
    count: usize,
    first_strand: u32,
    index: usize,
    lod: &LodOptions,
    reach: (Vec3, f64, f64),
    bounce_floor: Option<usize>,
) -> Result<AssetLevels, BuildError> {
    let mut levels = Vec::new();
    let mut parts: Vec<(Vec<Segment>, Vec<f32>, Vec<u32>)> = Vec::new();
    let per = asset.len().checked_div(count).unwrap_or(0);
    let roots: Vec<Vec3> = (0..count).map(|s| v3(asset[s * per].p0)).collect();
    let rank = crate::lod::morton_ranks(&roots);
    // Coarse levels first (they read the strands), then level 0 takes the strands themselves
    // (no copy of the largest level).
    let mut coarse = Vec::new();
    for &k in &crate::lod::LEVEL_GROUP_SIZES[1..] {
        let t = Instant::now();
        let a = crate::lod::aggregate(index, &asset, count, k as usize)?;
        coarse.push((k, t.elapsed().as_secs_f64(), (a.segments, a.seg_rho, a.strand_n)));
    }
    let level0 = (vec![1.0; asset.len()], vec![1; count]);
    let all = std::iter::once((1, 0.0, (asset, level0.0, level0.1))).chain(coarse);
    for (k, aggregate_s, (segs, rho, n)) in all {
        levels.push(LodLevel {
            k,
            built: false,
            width: crate::lod::median_width(&segs),
            first_segment: 0,
            segments: 0,
            first_strand: 0,
            strands: 0,
            aggregated_strands: n.len() as u32,
            bvh: None,
            aggregate_s,
            bvh_build_s: 0.0,
        });
        parts.push((segs, rho, n));
    }
    let widths: Vec<f64> = levels.iter().map(|l| l.width).collect();
    // The asset's box over every level, built or not (the level choice reads where a ray enters
    // it, which must not depend on pruning), padded like the BVH boxes (f32 bounds of f64
    // geometry).
    let (mut lo, mut hi) = (Vec3::splat_f(f64::INFINITY), Vec3::splat_f(f64::NEG_INFINITY));
    for g in parts.iter().flat_map(|p| &p.0) {
        let (a, b) = g.bounds();
        lo = lo.min(v3(a));
        hi = hi.max(v3(b));
    }
    let pad = |v: Vec3| Vec3::splat_f(1e-6 * (1.0 + v.abs().max_component()));
    let (lo, hi) = (lo - pad(lo), hi + pad(hi));
    let (eye, spread, cap) = reach;
    let nearest = eye.max(lo).min(hi);
    let footprints = (spread * (nearest - eye).length().min(cap), spread * cap);
    let selectable = crate::lod::selectable_levels(&widths, lod.fraction, footprints, bounce_floor);
    let mut next_strand = first_strand;
    for ((lev, (segs, rho, n)), sel) in levels.iter_mut().zip(parts).zip(selectable) {
        if !(sel || lod.build_all_levels) || n.is_empty() {
            continue;
        }
        lev.built = true;
        lev.first_segment = out.segments.len() as u32;
        lev.segments = segs.len() as u32;
        lev.first_strand = next_strand;
        lev.strands = n.len() as u32;
        out.append_aggregated(segs, rho, n, next_strand);
        next_strand += lev.strands;
    }
    let built: Vec<usize> = levels.iter().enumerate().filter(|(_, l)| l.built).map(|(i, _)| i).collect();
    let single_level = (built.len() == 1).then(|| built[0] as u8);
    let coarsest_built = built.last().copied().unwrap_or(0);
    let built_for = (0..levels.len()).map(|l| built.iter().copied().find(|&b| b >= l).unwrap_or(coarsest_built) as u8).collect();
    Ok(AssetLevels { levels, widths, rank, lo, hi, single_level, built_for })
}

/// BVH build references of `segments[range]` (ids = indices).
fn segment_refs(segments: &[Segment], range: std::ops::Range<usize>) -> Vec<BuildRef> {
    use rayon::prelude::*;
    segments[range.clone()]
        .par_iter()
        .zip(range.into_par_iter())
        .map(|(s, i)| {
            let (min, max) = s.bounds();
            BuildRef { min, max, id: i as u32 }
        })
        .collect()
}

/// Stores `segments[range]` (and their strand ids and ρ) in the leaf order of `bvh` and
/// renumbers its ids, so a traversal reads neighbouring segments from neighbouring memory
/// instead of chasing ids across the whole array.
fn reorder_in_leaf_order(bvh: &mut Accel, range: std::ops::Range<usize>, segments: &mut [Segment], seg_strand: &mut [u32], seg_rho: &mut [f32]) {
    let mut new_seg = Vec::with_capacity(range.len());
    let mut new_strand = Vec::with_capacity(range.len());
    let mut new_rho = Vec::with_capacity(range.len());
    let has_rho = !seg_rho.is_empty();
    for p in bvh.prims_mut().iter_mut() {
        let i = *p as usize;
        if range.contains(&i) {
            new_seg.push(segments[i]);
            new_strand.push(seg_strand[i]);
            if has_rho {
                new_rho.push(seg_rho[i]);
            }
            *p = (range.start + new_seg.len() - 1) as u32;
        }
    }
    debug_assert_eq!(new_seg.len(), range.len());
    segments[range.clone()].copy_from_slice(&new_seg);
    seg_strand[range.clone()].copy_from_slice(&new_strand);
    if has_rho {
        seg_rho[range].copy_from_slice(&new_rho);
    }
}

fn push_fur_material(materials: &mut Vec<Material>, p: FiberParams) -> u32 {
    materials.push(Material::Fur(Box::new(FurBcsdf::new(p))));
    (materials.len() - 1) as u32
}

trait SplatF {
    fn splat_f(v: f64) -> Self;
}
impl SplatF for Vec3 {
    fn splat_f(v: f64) -> Self {
        Vec3::new(v, v, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obj_parsing() {
        let obj = "# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1/1 2/2/2 3 4\n";
        let tris = load_obj(obj, 2.0, Vec3::new(0.0, 0.0, 1.0)).unwrap();
        assert_eq!(tris.len(), 2);
        assert_eq!(tris[0].v[2], [2.0, 2.0, 1.0]);
        let e = load_obj("v 0 0 0\nf 1 2 3\n", 1.0, Vec3::ZERO).unwrap_err();
        assert_eq!(e, "line 2: face index 2 out of range (1..=1)");
        let tris = load_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n", 1.0, Vec3::ZERO).unwrap();
        assert_eq!(tris.len(), 1);
    }

    #[test]
    fn square_faces_its_normal() {
        for n in [Vec3::Y, Vec3::new(0.0, 0.0, -1.0), Vec3::new(1.0, 1.0, 0.0).normalized()] {
            let t = square(Vec3::ZERO, n, 2.0);
            assert!(t[0].normal().dot(n) > 0.999 && t[1].normal().dot(n) > 0.999);
            assert!((t[0].area() + t[1].area() - 4.0).abs() < 1e-6);
        }
    }
}
