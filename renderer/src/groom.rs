//! Growing fur: strands rooted on a surface (`[[fur]]`) and straight parallel blocks
//! (`[[block]]`), as chains of round segments.
//!
//! Invariant: every strand of an asset has the same segment count and is stored contiguously,
//! root first; each strand draws from its own random stream, so an asset is the same for any
//! thread count.

use crate::geometry::{v3, Segment, Sphere, Triangle};
use crate::spec::{BlockSpec, FurSpec};
use bcsdf::sampling::{uniform_sphere, Rng};
use bcsdf::Vec3;

/// A surface fur can grow on.
#[derive(Debug)]
pub enum GrowSurface {
    Sphere(Sphere),
    /// Triangles with cumulative areas.
    Triangles { tris: Vec<Triangle>, cdf: Vec<f64> },
}

impl GrowSurface {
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

/// Grows one strand: returns its vertices and radii.
fn grow_strand(fs: &FurSpec, root: Vec3, n: Vec3, rng: &mut Rng, out: &mut Vec<Segment>) {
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

/// The strands of one `[[fur]]` asset grown on `surf`, in parallel chunks, deterministically
/// (one random stream per strand).
pub fn grow_fur(fs: &FurSpec, surf: &GrowSurface) -> Vec<Segment> {
    use rayon::prelude::*;
    let chunk = 4096usize;
    let count = fs.count as usize;
    let chunks: Vec<Vec<Segment>> = (0..count.div_ceil(chunk))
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
        .collect();
    chunks.into_iter().flatten().collect()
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
