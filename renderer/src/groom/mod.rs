//! Growing fur: strands rooted on a surface (`[[fur]]`), optionally clumped around guide
//! strands and in two populations (undercoat and guard hairs), and straight parallel blocks
//! (`[[block]]`), as chains of round segments.
//!
//! Invariant: every strand of an asset has the same segment count and is stored contiguously,
//! root first; each strand draws from its own random stream, so an asset is the same for any
//! thread count.

mod clump;

use crate::geometry::{v3, Segment, Sphere, Triangle};
use crate::spec::{BlockSpec, FurSpec};
use bcsdf::sampling::{uniform_sphere, Rng};
use bcsdf::{FiberParams, Vec3};

/// A surface fur can grow on.
#[derive(Debug)]
pub enum GrowSurface {
    Sphere(Sphere),
    /// Triangles with cumulative areas.
    Triangles { tris: Vec<Triangle>, cdf: Vec<f64> },
}

impl GrowSurface {
    /// Area in m².
    pub fn area(&self) -> f64 {
        match self {
            GrowSurface::Sphere(s) => 4.0 * bcsdf::math::PI * s.radius * s.radius,
            GrowSurface::Triangles { cdf, .. } => cdf.last().copied().unwrap_or(0.0),
        }
    }

    /// Root position and outward unit normal for two uniforms.
    fn sample(&self, u0: f64, u1: f64, u2: f64) -> (Vec3, Vec3) {
        match self {
            GrowSurface::Sphere(s) => {
                // The sphere's +y is the sampler's +z.
                let w = uniform_sphere(u0, u1);
                let n = Vec3::new(w.x, w.z, w.y);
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

/// The shape parameters of one population (the undercoat's are the `[[fur]]` fields, the guard
/// hairs' replace the length and radius).
#[derive(Clone, Copy, Debug)]
struct Shape {
    length: f64,
    length_jitter: f64,
    radius: f64,
}

/// Grows one strand from `root` along the surface normal `n`: its `segments + 1` vertices and
/// radii, root first, in `out` (cleared first).
fn grow_strand(fs: &FurSpec, shape: Shape, root: Vec3, n: Vec3, rng: &mut Rng, out: &mut Vec<(Vec3, f64)>) {
    out.clear();
    let (t1, t2) = n.orthonormal_basis();
    // Initial direction: the normal, tilted at random by up to `randomness` × 90°.
    let tilt = fs.randomness * bcsdf::math::FRAC_PI_2 * rng.uniform().sqrt();
    let az = bcsdf::math::TAU * rng.uniform();
    let mut dir = (n * tilt.cos() + (t1 * az.cos() + t2 * az.sin()) * tilt.sin()).normalized();
    let length = shape.length * (1.0 - shape.length_jitter * rng.uniform());
    let nseg = fs.segments as usize;
    let step = length / nseg as f64;
    let (e1, e2) = dir.orthonormal_basis();
    let curl_phase = bcsdf::math::TAU * rng.uniform();
    let wave_phase = bcsdf::math::TAU * rng.uniform();
    let gravity = Vec3::new(0.0, -1.0, 0.0);
    let mut base = root;
    let r_at = |s: f64| shape.radius * (1.0 - s * (1.0 - fs.taper));
    out.push((root, r_at(0.0)));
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
        out.push((base + curl + wave, r_at(s)));
    }
}

/// A strand that copies `guide`'s shape from `root`, `scale` times as long, with the radii of
/// `shape`: vertex k is root + scale · (guide_k − guide_0).
fn follow_guide(guide: &[(Vec3, f64)], root: Vec3, scale: f64, fs: &FurSpec, shape: Shape, out: &mut Vec<(Vec3, f64)>) {
    out.clear();
    let nseg = guide.len().saturating_sub(1).max(1) as f64;
    let g0 = guide[0].0;
    out.extend(guide.iter().enumerate().map(|(k, g)| (root + (g.0 - g0) * scale, shape.radius * (1.0 - (k as f64 / nseg) * (1.0 - fs.taper)))));
}

/// Appends the segments of the strand with vertices `v` (root first).
fn push_segments(v: &[(Vec3, f64)], out: &mut Vec<Segment>) {
    out.extend(v.windows(2).map(|w| Segment::new(w[0].0, w[0].1, w[1].0, w[1].1)));
}

/// One population of a grown `[[fur]]` asset: its strands (stored one after the other, root
/// first, `segments` each), their material and, when clumped, each strand's clump (its guide's
/// index; both populations of an asset share the guides; a stray's is [`NO_CLUMP`]).
#[derive(Debug)]
pub struct GrownFur {
    pub segments: Vec<Segment>,
    pub strands: usize,
    pub material: FiberParams,
    pub clumps: Option<Vec<u32>>,
}

/// The clump id of a stray strand: it follows its guide's shape but belongs to no clump, so
/// level of detail keeps it a single fiber (`docs/lod.md`, "Grouping rule").
pub const NO_CLUMP: u32 = u32::MAX;

/// Most strands one `[[fur]]` asset may grow.
pub const MAX_STRANDS: f64 = 2_147_483_648.0;

/// Salt of the guides' random streams (the strands use the asset's seed as it is, so an
/// unclumped asset grows exactly as before clumping existed).
const GUIDE_SALT: u64 = 0x9e37_79b9_7f4a_7c15;

/// The strands of one `[[fur]]` asset grown on `surf`: the undercoat and, with `[fur.guard]`,
/// the guard hairs, in parallel chunks, deterministically (one random stream per strand and
/// per guide). Errors name the fields that make the asset impossible.
pub fn grow_fur(fs: &FurSpec, surf: &GrowSurface) -> Result<Vec<GrownFur>, String> {
    use rayon::prelude::*;
    let area = surf.area();
    let total = fs.count.on_area(area);
    if !(total <= MAX_STRANDS) {
        return Err(format!("`density` × the area of `{}` ({:.4} cm²) gives {total:.3e} strands, more than the {MAX_STRANDS} one asset may have", fs.on, area * 1e4));
    }
    let total = total as usize;
    let guard_count = fs.guard.as_ref().map_or(0, |g| ((total as f64) * g.fraction).round() as usize).min(total);
    let under_count = total - guard_count;
    let nseg = fs.segments as usize;
    if (total as u64) * (nseg as u64) >= crate::scene::PLANE_BASE as u64 {
        return Err(format!("{total} strands × {nseg} segments is more than the renderer's {} primitives", crate::scene::PLANE_BASE));
    }

    let undercoat = Shape { length: fs.length, length_jitter: fs.length_jitter, radius: fs.radius };
    // Guides: one per `clump.size` strands, grown like the undercoat.
    let guides: Option<(Vec<Vec<(Vec3, f64)>>, clump::GuideGrid)> = fs.clump.map(|c| {
        let m = total.div_ceil(c.size as usize).max(1);
        let shape = undercoat;
        let verts: Vec<Vec<(Vec3, f64)>> = (0..m)
            .into_par_iter()
            .map(|j| {
                let mut rng = Rng::for_stream(fs.seed ^ GUIDE_SALT, j as u64);
                let (p, n) = surf.sample(rng.uniform(), rng.uniform(), rng.uniform());
                let mut v = Vec::with_capacity(nseg + 1);
                grow_strand(fs, shape, p, n, &mut rng, &mut v);
                v
            })
            .collect();
        let roots: Vec<Vec3> = verts.iter().map(|v| v[0].0).collect();
        // The cell: the mean guide spacing on the surface, or along its longest extent when that
        // is larger (a long thin strip of mesh, whose guides lie on a line), so the nearest guide
        // is always a few cells away.
        let (lo, hi) = roots.iter().fold((crate::geometry::splat(f64::INFINITY), crate::geometry::splat(f64::NEG_INFINITY)), |(lo, hi), r| (lo.min(*r), hi.max(*r)));
        let extent = (hi - lo).max_component();
        let cell = (area / m as f64).sqrt().max(extent / m as f64);
        (verts, clump::GuideGrid::new(roots, cell))
    });

    // One population: strands `first..first + count` of the asset's streams. Clumped strands
    // copy their guide's shape from their own root, scaled to their length (production tools'
    // child strands); strays are not attracted.
    let grow = |first: usize, count: usize, shape: Shape, attraction: f64| -> (Vec<Segment>, Option<Vec<u32>>) {
        let chunk = 4096usize;
        let parts: Vec<(Vec<Segment>, Vec<u32>)> = (0..count.div_ceil(chunk))
            .into_par_iter()
            .map(|c| {
                let range = c * chunk..((c + 1) * chunk).min(count);
                let mut out = Vec::with_capacity(range.len() * nseg);
                let mut ids = Vec::new();
                let mut v = Vec::with_capacity(nseg + 1);
                for s in range {
                    let mut rng = Rng::for_stream(fs.seed, (first + s) as u64);
                    let (p, n) = surf.sample(rng.uniform(), rng.uniform(), rng.uniform());
                    match (&guides, fs.clump) {
                        (Some((gv, grid)), Some(cs)) => {
                            let g = grid.nearest(p).unwrap_or(0);
                            let guide = &gv[g as usize];
                            let stray = rng.uniform() < cs.stray;
                            ids.push(if stray { NO_CLUMP } else { g });
                            // Guard hairs are `length / fs.length` times as long as their guide.
                            let scale = (shape.length / fs.length) * (1.0 - shape.length_jitter * rng.uniform());
                            follow_guide(guide, p, scale, fs, shape, &mut v);
                            if !stray {
                                clump::attract(&mut v, guide, attraction, cs.exponent);
                            }
                        }
                        _ => grow_strand(fs, shape, p, n, &mut rng, &mut v),
                    }
                    push_segments(&v, &mut out);
                }
                (out, ids)
            })
            .collect();
        let clumped = guides.is_some();
        let mut segs = Vec::with_capacity(count * nseg);
        let mut ids = Vec::with_capacity(if clumped { count } else { 0 });
        for (s, i) in parts {
            segs.extend(s);
            ids.extend(i);
        }
        (segs, clumped.then_some(ids))
    };

    let mut out = Vec::new();
    let attraction = fs.clump.map_or(0.0, |c| c.attraction);
    let (segments, clumps) = grow(0, under_count, undercoat, attraction);
    out.push(GrownFur { segments, strands: under_count, material: fs.material, clumps });
    if let Some(g) = &fs.guard {
        if guard_count > 0 {
            let (segments, clumps) = grow(under_count, guard_count, Shape { length: g.length, length_jitter: g.length_jitter, radius: g.radius }, g.attraction);
            out.push(GrownFur { segments, strands: guard_count, material: g.material, clumps });
        }
    }
    Ok(out)
}

/// The straight strands of one `[[block]]`: roots uniform over its cross-section.
pub fn grow_block(b: &BlockSpec) -> Vec<Segment> {
    let axis = Vec3::new(b.axis[0], b.axis[1], b.axis[2]).normalized();
    let (e1, e2) = axis.orthonormal_basis();
    let center = Vec3::new(b.center[0], b.center[1], b.center[2]);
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
    asset
}
