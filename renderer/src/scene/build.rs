//! Building a scene from its spec: surfaces, fur (grown, then aggregated or split into LoD
//! levels), lights, and the BVHs. Every step is deterministic for any thread count.

use super::{BuildError, BuildTimings, FurAsset, Scene, Surfaces, NO_PRIM, PLANE_BASE};
use crate::accel::{Accel, BuildRef, BvhKind};
use crate::camera::Camera;
use crate::geometry::{splat, v3, Plane, Segment, Sphere, Triangle};
use crate::groom::{grow_block, grow_fur, GrowSurface};
use crate::light::{Environment, Light, LightSet};
use crate::lod::{self, add_asset_levels, AssetLevels, LodOptions, LodRule, Method};
use crate::material::Material;
use crate::obj::load_obj;
use crate::spec::{EnvSpec, SceneSpec};
use crate::strands::Strands;
use bcsdf::{FiberParams, FurBcsdf, Rgb, Vec3};
use std::path::Path;
use std::time::Instant;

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

fn push_material(materials: &mut Vec<Material>, m: Material) -> u32 {
    materials.push(m);
    (materials.len() - 1) as u32
}

fn push_fur_material(materials: &mut Vec<Material>, p: FiberParams) -> u32 {
    push_material(materials, Material::Fur(Box::new(FurBcsdf::new(p))))
}

/// How far from the origin a set of f32 values reaches: the largest |v|, infinite when any
/// value is NaN or infinite (`f32::min`/`max` would drop a NaN from a bounding box, so the
/// points and radii are checked themselves).
fn reach(values: impl Iterator<Item = f32>) -> f64 {
    values.fold(0.0f64, |m, v| if v.is_finite() { m.max((v as f64).abs()) } else { f64::INFINITY })
}

/// Refuses geometry reaching beyond [`MAX_COORDINATE`](super::MAX_COORDINATE) or not finite:
/// the BVH builders bin centroids over the scene's extent in f32 and index out of range on it.
fn check_reach(field: impl FnOnce() -> String, fields: &'static str, values: impl Iterator<Item = f32>) -> Result<(), BuildError> {
    let r = reach(values);
    if r <= super::MAX_COORDINATE { Ok(()) } else { Err(BuildError::OutOfRange { field: field(), reach: r, fields }) }
}

fn segment_values(s: &Segment) -> impl Iterator<Item = f32> + '_ {
    s.p0.iter().chain(s.p1.iter()).copied().chain([s.r0, s.r1])
}

fn triangle_values(t: &Triangle) -> impl Iterator<Item = f32> + '_ {
    t.v.iter().flatten().copied()
}

/// Surfaces fur may be grown on, by name (None for infinite planes).
type Named = Vec<(String, Option<GrowSurface>)>;

fn add_name(named: &mut Named, field: String, name: &Option<String>, s: Option<GrowSurface>) -> Result<(), BuildError> {
    if let Some(n) = name {
        if named.iter().any(|(m, _)| m == n) {
            return Err(BuildError::DuplicateName { field, name: n.clone() });
        }
        named.push((n.clone(), s));
    }
    Ok(())
}

/// Spheres, planes and meshes, with their Lambertian materials and the named surfaces.
fn build_surfaces(spec: &SceneSpec, base_dir: &Path, materials: &mut Vec<Material>) -> Result<(Surfaces, Named), BuildError> {
    let mut s = Surfaces::default();
    let mut named = Named::new();
    let lambert = |materials: &mut Vec<Material>, c: Rgb| push_material(materials, Material::Lambert(c));
    for (i, sp) in spec.sphere.iter().enumerate() {
        let sph = Sphere { center: vec(sp.center.0), radius: sp.radius.0 };
        let (lo, hi) = sph.bounds();
        check_reach(|| format!("sphere[{i}]"), "`center` and `radius`", lo.into_iter().chain(hi))?;
        let m = lambert(materials, sp.albedo.0);
        s.spheres.push(sph);
        s.sphere_material.push(m);
        add_name(&mut named, format!("sphere[{i}].name"), &sp.name, Some(GrowSurface::Sphere(sph)))?;
    }
    for (i, p) in spec.plane.iter().enumerate() {
        let normal = vec(p.normal.0).normalized();
        let point = vec(p.point.0);
        let m = lambert(materials, p.albedo.0);
        match p.size {
            Some(size) => {
                let tris = square(point, normal, size.0);
                check_reach(|| format!("plane[{i}]"), "`point` and `size`", tris.iter().flat_map(triangle_values))?;
                for t in tris {
                    s.triangles.push(t);
                    s.tri_material.push(m);
                }
                let cdf = vec![tris[0].area(), tris[0].area() + tris[1].area()];
                add_name(&mut named, format!("plane[{i}].name"), &p.name, Some(GrowSurface::Triangles { tris: tris.to_vec(), cdf }))?;
            }
            None => {
                s.planes.push((Plane { point, normal }, m));
                add_name(&mut named, format!("plane[{i}].name"), &p.name, None)?;
            }
        }
    }
    for (i, ms) in spec.mesh.iter().enumerate() {
        let path = base_dir.join(&ms.obj);
        let text = std::fs::read_to_string(&path).map_err(|e| BuildError::Obj { index: i, message: format!("cannot read {}: {e}", path.display()) })?;
        let tris = load_obj(&text, ms.scale.0, vec(ms.translate.0)).map_err(|e| BuildError::Obj { index: i, message: format!("{}: {e}", path.display()) })?;
        check_reach(|| format!("mesh[{i}]"), "`scale`, `translate` and the OBJ file's vertices", tris.iter().flat_map(triangle_values))?;
        let m = lambert(materials, ms.albedo.0);
        let mut cdf = Vec::with_capacity(tris.len());
        let mut acc = 0.0;
        for t in &tris {
            acc += t.area();
            cdf.push(acc);
            s.triangles.push(*t);
            s.tri_material.push(m);
        }
        add_name(&mut named, format!("mesh[{i}].name"), &ms.name, Some(GrowSurface::Triangles { tris, cdf }))?;
    }
    Ok((s, named))
}

/// One grown fur asset: its segments, strand count, material and (when clumped) each strand's
/// clump.
struct Grown {
    segments: Vec<Segment>,
    count: usize,
    material: u32,
    clumps: Option<Vec<u32>>,
}

/// Every `[[fur]]` and `[[block]]` asset grown, in spec order.
fn grow_assets(spec: &SceneSpec, named: &Named, materials: &mut Vec<Material>) -> Result<Vec<Grown>, BuildError> {
    let mut grown = Vec::new();
    for (i, fs) in spec.fur.iter().enumerate() {
        let surf = match named.iter().find(|(n, _)| *n == fs.on) {
            None => {
                let known: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
                return Err(BuildError::UnknownSurface { index: i, name: fs.on.clone(), known: if known.is_empty() { "none".into() } else { known.join(", ") } });
            }
            Some((_, None)) => return Err(BuildError::InfinitePlane { index: i, name: fs.on.clone() }),
            Some((_, Some(s))) => s,
        };
        let populations = grow_fur(fs, surf).map_err(|message| BuildError::Groom { index: i, message })?;
        for p in populations {
            check_reach(|| format!("fur[{i}]"), "`length`, `radius`, `curl_radius`, `curl_turns`, `wave_amplitude`, `wave_frequency`, `droop` and the surface it grows on", p.segments.iter().flat_map(segment_values))?;
            let material = push_fur_material(materials, p.material);
            grown.push(Grown { segments: p.segments, count: p.strands, material, clumps: p.clumps });
        }
    }
    for (i, b) in spec.block.iter().enumerate() {
        let material = push_fur_material(materials, b.material);
        let segs = grow_block(b);
        check_reach(|| format!("block[{i}]"), "`center`, `length`, `width`, `height` and `radius`", segs.iter().flat_map(segment_values))?;
        grown.push(Grown { segments: segs, count: b.count as usize, material, clumps: None });
    }
    Ok(grown)
}

/// The bounds of a set of segments (infinite when empty).
fn bounds(segs: &[Segment]) -> (Vec3, Vec3) {
    let (mut lo, mut hi) = (splat(f64::INFINITY), splat(f64::NEG_INFINITY));
    for g in segs {
        let (a, b) = g.bounds();
        lo = lo.min(v3(a));
        hi = hi.max(v3(b));
    }
    (lo, hi)
}

/// Appends one fur asset's strands (`count` strands stored one after the other): as they are, or
/// aggregated into groups of `group` ([`lod::aggregate`]). Returns the strands appended.
#[allow(clippy::too_many_arguments)]
fn add_asset(out: &mut Strands, asset: Vec<Segment>, count: usize, clumps: Option<&[u32]>, first_strand: u32, group: Option<u32>, index: usize, lod_s: &mut f64) -> Result<u32, BuildError> {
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
            let a = lod::aggregate(index, &asset, count, k as usize, clumps)?;
            let n = a.strand_n.len();
            out.append_aggregated(a.segments, a.seg_rho, a.strand_n, first_strand);
            *lod_s += t.elapsed().as_secs_f64();
            Ok(n as u32)
        }
    }
}

fn build_lights(spec: &SceneSpec) -> Result<(Vec<Light>, Option<Environment>), BuildError> {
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
    Ok((lights, environment))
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
    /// asset's strands by aggregated strands of about `lod.group_size` fibers, `lod` builds the
    /// levels a ray can select ([`crate::lod`]).
    pub fn build_lod(spec: &SceneSpec, name: &str, base_dir: &Path, kind: BvhKind, lod: LodOptions) -> Result<Scene, BuildError> {
        lod.validate()?;
        let mut materials: Vec<Material> = Vec::new();
        let (surfaces, named) = build_surfaces(spec, base_dir, &mut materials)?;
        let t_groom = Instant::now();
        let grown = grow_assets(spec, &named, &mut materials)?;
        let groom_s = t_groom.elapsed().as_secs_f64();

        let cam = &spec.camera;
        let camera = Camera::new(vec(cam.from), vec(cam.to), vec(cam.up), cam.fov);
        let mut levels = lod::Hierarchy { spread: 2.0 * camera.tan_half / lod.image_height.max(1) as f64, fraction: lod.fraction, ..Default::default() };
        // D: the farthest corner of the grown fur's bounds from the camera. The grown strands'
        // bounds: for `lod` the scene's bounds (light selection centre, ray epsilons) come from
        // these, so they do not depend on which levels are built.
        let (mut grown_lo, mut grown_hi) = (splat(f64::INFINITY), splat(f64::NEG_INFINITY));
        for g in &grown {
            let (lo, hi) = bounds(&g.segments);
            grown_lo = grown_lo.min(lo);
            grown_hi = grown_hi.max(hi);
            if lo.is_finite() && hi.is_finite() {
                for c in 0..8 {
                    let corner = Vec3::new(if c & 1 == 0 { lo.x } else { hi.x }, if c & 2 == 0 { lo.y } else { hi.y }, if c & 4 == 0 { lo.z } else { hi.z });
                    levels.max_distance = levels.max_distance.max((corner - camera.from).length());
                }
            }
        }
        let bounce_k_level = lod::LEVEL_GROUP_SIZES.iter().position(|&k| k == lod.bounce_k).unwrap_or(0);
        levels.bounce_floor = (lod.method == Method::Lod && lod.rule == LodRule::Bounce).then_some(bounce_k_level as u8);

        // Fur: as grown, aggregated, or split into levels.
        let mut strands = Strands::default();
        let mut fur = Vec::new();
        let (mut strand_count, mut source_strands) = (0u64, 0u64);
        let mut timings = BuildTimings { groom_s, ..Default::default() };
        let group = (lod.method != Method::Reference).then_some(lod.group_size);
        for (index, Grown { segments: asset, count, material, clumps }) in grown.into_iter().enumerate() {
            let first_segment = strands.segments.len() as u32;
            let first_strand = strand_count as u32;
            let n = if lod.method == Method::Lod {
                let reach = (camera.from, levels.spread, levels.max_distance);
                let a: AssetLevels = add_asset_levels(&mut strands, asset, count, clumps.as_deref(), first_strand, index, &lod, reach, levels.bounce_floor.map(|l| l as usize))?;
                let n = a.levels.iter().map(|l| l.strands).sum();
                timings.lod_s += a.levels.iter().map(|l| l.aggregate_s).sum::<f64>();
                levels.assets.push(a);
                n
            } else {
                add_asset(&mut strands, asset, count, clumps.as_deref(), first_strand, group, index, &mut timings.lod_s)?
            };
            source_strands += count as u64;
            strand_count += n as u64;
            fur.push(FurAsset { first_segment, first_strand, strands: n, segments: strands.segments.len() as u32 - first_segment, material, clumps });
        }
        let total = strands.segments.len() as u64 + surfaces.triangles.len() as u64 + surfaces.spheres.len() as u64;
        if total >= PLANE_BASE as u64 || strand_count >= NO_PRIM as u64 {
            return Err(BuildError::TooLarge(total));
        }
        let (lights, environment) = build_lights(spec)?;

        let t0 = Instant::now();
        let (bvh, (mut lo, mut hi)) = build_bvhs(&mut strands, &surfaces, &mut levels, kind, lod.method);
        if !levels.assets.is_empty() {
            lo = lo.min(grown_lo);
            hi = hi.max(grown_hi);
        }
        timings.bvh_s = t0.elapsed().as_secs_f64();
        let centre = if lo.is_finite() && hi.is_finite() { (lo + hi) * 0.5 } else { vec(cam.to) };
        let lights = LightSet::new(lights, environment, centre);
        let mut scale = vec(cam.from).abs().max_component().max(1e-3);
        if lo.is_finite() && hi.is_finite() {
            scale = scale.max(lo.abs().max_component()).max(hi.abs().max_component());
        }
        let network = super::network_for(crate::network::default_model(), &lod, &fur, &strands, &materials)?;
        let scene = Scene {
            name: name.to_string(),
            camera,
            strands,
            surfaces,
            fur,
            materials,
            lights,
            bvh,
            strand_count,
            source_strands,
            scale,
            lod,
            levels,
            network,
            timings,
        };
        Ok(scene)
    }
}

/// The scene's BVH over segments, then triangles, then spheres (for `lod`: only the assets with
/// one built level, the others get one BVH per built level), with every BVH's segments stored
/// in its leaf order. Returns the BVH and the bounds of what it holds.
fn build_bvhs(strands: &mut Strands, surfaces: &Surfaces, levels: &mut lod::Hierarchy, kind: BvhKind, method: Method) -> (Accel, (Vec3, Vec3)) {
    let nseg = strands.segments.len();
    let ntri = surfaces.triangles.len();
    let single_levels = |levels: &lod::Hierarchy| -> Vec<std::ops::Range<usize>> {
        levels
            .assets
            .iter()
            .filter_map(|a| a.single_level.map(|l| &a.levels[l as usize]))
            .map(|lev| lev.first_segment as usize..(lev.first_segment + lev.segments) as usize)
            .collect()
    };
    let mut refs: Vec<BuildRef> = if method == Method::Lod { single_levels(levels).into_iter().flat_map(|r| strands.refs(r)).collect() } else { strands.refs(0..nseg) };
    refs.extend(surfaces.triangles.iter().enumerate().map(|(i, t)| {
        let (min, max) = t.bounds();
        BuildRef { min, max, id: (nseg + i) as u32 }
    }));
    refs.extend(surfaces.spheres.iter().enumerate().map(|(i, s)| {
        let (min, max) = s.bounds();
        BuildRef { min, max, id: (nseg + ntri + i) as u32 }
    }));
    let (mut lo, mut hi) = (splat(f64::INFINITY), splat(f64::NEG_INFINITY));
    for r in &refs {
        lo = lo.min(v3(r.min));
        hi = hi.max(v3(r.max));
    }
    let mut bvh = Accel::build(refs, kind, &strands.segments);
    if method != Method::Lod {
        strands.reorder_in_leaf_order(&mut bvh, 0..nseg);
    }
    for range in single_levels(levels) {
        strands.reorder_in_leaf_order(&mut bvh, range);
    }
    for a in levels.assets.iter_mut().filter(|a| a.single_level.is_none()) {
        for lev in a.levels.iter_mut().filter(|l| l.built) {
            let tl = Instant::now();
            let range = lev.first_segment as usize..(lev.first_segment + lev.segments) as usize;
            let mut b = Accel::build(strands.refs(range.clone()), kind, &strands.segments);
            strands.reorder_in_leaf_order(&mut b, range);
            lev.bvh = Some(b);
            lev.bvh_build_s = tl.elapsed().as_secs_f64();
        }
    }
    (bvh, (lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_faces_its_normal() {
        for n in [Vec3::Y, Vec3::new(0.0, 0.0, -1.0), Vec3::new(1.0, 1.0, 0.0).normalized()] {
            let t = square(Vec3::ZERO, n, 2.0);
            assert!(t[0].normal().dot(n) > 0.999 && t[1].normal().dot(n) > 0.999);
            assert!((t[0].area() + t[1].area() - 4.0).abs() < 1e-6);
        }
    }
}
