//! Ray–segment (truncated cone) and ray–sphere intersection against a brute-force f64
//! reference: the signed distance g(t) of the ray point from the surface is convex along the
//! ray (a norm of an affine map minus an affine radius), so a golden-section search finds its
//! minimum and bisection its first root, with no quadratic formula. Rays are random, grazing
//! (distance from the axis = radius × (1 ± 1e-12 … 1e-6)), near-parallel to the axis, at
//! coordinates up to 10⁴ m; segments include zero length, zero radius and cones.

use super::{draw, Check, Component, Kind};
use bcsdf::sampling::{uniform_sphere, Rng};
use bcsdf::Vec3;
use renderer::geometry::{Ray, Segment, Sphere};

/// The reference's verdict for one ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    Miss,
    /// First root and the slope of g there.
    Hit(f64, f64),
    /// Within rounding of tangency or of the segment's rim: either answer is right.
    Ambiguous,
}

/// Golden-section minimum of a convex `g` on [a, b]: (t*, g(t*)).
fn minimise(g: &impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> (f64, f64) {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - r * (b - a), a + r * (b - a));
    let (mut g1, mut g2) = (g(x1), g(x2));
    for _ in 0..120 {
        if g1 < g2 {
            b = x2;
            x2 = x1;
            g2 = g1;
            x1 = b - r * (b - a);
            g1 = g(x1);
        } else {
            a = x1;
            x1 = x2;
            g1 = g2;
            x2 = a + r * (b - a);
            g2 = g(x2);
        }
    }
    let candidates = [(a, g(a)), (b, g(b)), (x1, g1), (x2, g2)];
    candidates.into_iter().fold((a, f64::INFINITY), |m, c| if c.1 < m.1 { c } else { m })
}

/// A root of `g` in [a, b] with g(a) and g(b) of opposite signs.
fn bisect(g: &impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let ga = g(a) > 0.0;
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        if (g(m) > 0.0) == ga { a = m } else { b = m }
    }
    0.5 * (a + b)
}

/// First root of convex `g` on [ta, tb] (the ray's parameter range inside the slab), where
/// `delta` bounds the rounding error of g.
pub fn first_root(g: impl Fn(f64) -> f64, ta: f64, tb: f64, delta: f64) -> Verdict {
    if !(tb > ta) {
        return Verdict::Miss;
    }
    let (tm, gm) = minimise(&g, ta, tb);
    if gm > delta {
        return Verdict::Miss;
    }
    if gm >= -delta {
        return Verdict::Ambiguous;
    }
    let (ga, gb) = (g(ta), g(tb));
    if ga.abs() <= delta {
        return Verdict::Ambiguous;
    }
    let t = if ga > 0.0 {
        bisect(&g, ta, tm)
    } else if gb.abs() <= delta {
        return Verdict::Ambiguous;
    } else if gb > 0.0 {
        bisect(&g, tm, tb)
    } else {
        return Verdict::Miss;
    };
    let h = 1e-6 * (tb - ta).max(1e-300);
    let slope = (g((t + h).min(tb)) - g((t - h).max(ta))) / ((t + h).min(tb) - (t - h).max(ta));
    Verdict::Hit(t, slope)
}

/// Rounding bound of g for coordinates of magnitude `scale` (m): 256 ulps of the largest
/// coordinate. The renderer re-centres the ray origin (one rounding of |o| + t), forms squared
/// distances (the relative error of a difference of squares becomes an absolute error of a few
/// ulps of the coordinates after the square root) and stores nothing it has not rounded before.
pub fn delta(scale: f64) -> f64 {
    256.0 * f64::EPSILON * (1.0 + scale)
}

fn v(a: &[f64]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

fn round32(p: Vec3) -> Vec3 {
    Vec3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64)
}

fn random_dir(rng: &mut Rng) -> Vec3 {
    uniform_sphere(rng.uniform(), rng.uniform())
}

/// Offset (in radii) of a ray from the axis / centre: uniform, or grazing.
fn draw_h(rng: &mut Rng) -> f64 {
    let x = rng.uniform();
    let s = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
    if x < 0.4 {
        let e = [0.0, 1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6][rng.below(7) as usize];
        s * (1.0 + e)
    } else {
        draw::range(rng, -1.3, 1.3)
    }
}

/// A point: near the origin, or up to 10⁴ m away.
fn draw_centre(rng: &mut Rng) -> Vec3 {
    let s = if rng.uniform() < 0.4 { 1e4 } else { 1.0 };
    Vec3::new(draw::range(rng, -s, s), draw::range(rng, -s, s), draw::range(rng, -s, s))
}

fn check_ray(c: &mut Check<'_>, got: Option<f64>, verdict: Verdict, scale: f64) {
    let d = delta(scale);
    match (got, verdict) {
        (_, Verdict::Ambiguous) => c.tally.ambiguous += 1,
        (None, Verdict::Miss) => {}
        (Some(t), Verdict::Miss) => {
            c.ensure(Kind::Other, false, || format!("renderer hit at t = {t:e}, reference misses"));
        }
        (None, Verdict::Hit(t, _)) => {
            c.ensure(Kind::Other, false, || format!("renderer misses, reference hits at t = {t:e}"));
        }
        (Some(t), Verdict::Hit(tr, slope)) => {
            c.finite("t", t);
            // The root moves by δ / |g'| for an error δ of g; plus rounding of t itself.
            let tol = 4.0 * d / slope.abs().max(1e-300) + 64.0 * f64::EPSILON * tr.abs();
            c.discrepancy((t - tr).abs() / tr.abs().max(1e-300));
            c.ensure(Kind::Other, (t - tr).abs() <= tol, || format!("t = {t:e} vs reference {tr:e} (|Δ| {:e} > {tol:e})", (t - tr).abs()));
        }
    }
}

/// Case: p0 (3), p1 (3), r0, r1, ray origin (3), ray direction (3); points and radii are f32
/// values (the segment's storage).
#[derive(Debug)]
pub struct SegmentStress;

impl Component for SegmentStress {
    fn name(&self) -> &'static str {
        "ray–segment"
    }
    fn other_name(&self) -> &'static str {
        "hit/miss or t ≠ reference, bad hit record"
    }
    fn applies(&self) -> [bool; 3] {
        [false, false, false]
    }
    fn arity(&self) -> usize {
        14
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let p0 = round32(draw_centre(rng));
        let axis = random_dir(rng);
        let len = draw::pick(draw::log_range(rng, 1e-4, 1.0), rng, 0.1, &[0.0, 1e-7, 1e-3]);
        let p1 = round32(p0 + axis * len);
        let r0 = draw::pick(draw::log_range(rng, 1e-5, 1e-2), rng, 0.05, &[0.0]) as f32 as f64;
        let r1 = draw::pick(r0 * draw::range(rng, 0.3, 1.0), rng, 0.3, &[r0, 0.0]) as f32 as f64;
        let axis = p1 - p0;
        let l = axis.length();
        let u = if l > 0.0 { axis / l } else { Vec3::X };
        let x = rng.uniform();
        let d = if x < 0.1 {
            // Near-parallel to the axis.
            (u * if rng.uniform() < 0.5 { 1.0 } else { -1.0 } + random_dir(rng) * draw::log_range(rng, 1e-9, 1e-2)).normalized()
        } else if x < 0.2 {
            // Perpendicular to the axis.
            let (a, b) = u.orthonormal_basis();
            let phi = bcsdf::math::TAU * rng.uniform();
            a * phi.cos() + b * phi.sin()
        } else {
            random_dir(rng)
        };
        let s = draw::pick(rng.uniform(), rng, 0.1, &[0.0, 1.0]);
        let a = p0 + axis * s;
        let n = u.cross(d);
        let n = if n.length() > 1e-12 { n.normalized() } else { u.orthonormal_basis().0 };
        let q = a + n * (draw_h(rng) * (r0 + (r1 - r0) * s));
        let o = q - d * draw::log_range(rng, 1e-3, 100.0);
        [p0.x, p0.y, p0.z, p1.x, p1.y, p1.z, r0, r1, o.x, o.y, o.z, d.x, d.y, d.z].to_vec()
    }
    fn check(&self, c_: &[f64], c: &mut Check<'_>) {
        let seg = Segment::new(v(&c_[0..3]), c_[6], v(&c_[3..6]), c_[7]);
        let ray = Ray::new(v(&c_[8..11]), v(&c_[11..14]));
        let hit = seg.intersect(&ray, 0.0, f64::INFINITY);
        // The reference on the stored (f32) geometry.
        let (p0, p1) = (renderer::geometry::v3(seg.p0), renderer::geometry::v3(seg.p1));
        let (r0, r1) = (seg.r0 as f64, seg.r1 as f64);
        let axis = p1 - p0;
        let len = axis.length();
        // An axial error e moves the cone's surface by |k|·e (k = dr/ds, large for a flat, short
        // cone): the rounding bound scales with 1 + |k|. (The leading term |d⊥|² − (d·u)²k² also
        // cancels to ε·k² for such cones: five cones shorter than 10⁻⁴ of their radius disagreed
        // in 10⁷ cases until those were defined to have no surface, below.)
        let slope_k = if len > 0.0 { ((r1 - r0) / len).abs() } else { 0.0 };
        // The quadratic's constant term |w⊥|² − r² has an absolute error of ε·|w⊥|² (w⊥: the
        // re-centred origin's offset normal to the axis), which moves the surface by ε·|w⊥|²/2r:
        // the intrinsic conditioning of any quadratic solver, added to the bound (with the
        // radius floored at 1% of the largest, for tips tapering to 0).
        let centre = (p0 + p1) * 0.5;
        let wc = ray.at((centre - ray.o).dot(ray.d)) - p0;
        let wperp = if len > 0.0 { wc - axis * (wc.dot(axis) / (len * len)) } else { wc };
        let r_eff = r0.min(r1).max(0.01 * r0.max(r1));
        let quad = if r_eff > 0.0 { wperp.length_squared() / r_eff } else { 0.0 };
        let scale = ([p0, ray.o].iter().map(|p| p.abs().max_component()).fold(0.0, f64::max) + len) * (1.0 + slope_k) + quad;
        // By definition (`Segment::intersect`) a segment shorter than a thousandth of its
        // radius has no lateral surface: it is a flat disc without caps, which no strand is made
        // of. The same test on the same f64 values, so both sides agree on which those are.
        let verdict = if !(len > 1e-3 * r0.max(r1)) || !(r0.max(r1) > 0.0) || !ray.d.is_finite() {
            Verdict::Miss
        } else {
            let u = axis / len;
            let w = ray.o - p0;
            let (wu, du) = (w.dot(u), ray.d.dot(u));
            let g = |t: f64| {
                let q = w + ray.d * t;
                let x = wu + t * du;
                let perp = (q - u * x).length();
                perp - (r0 + (r1 - r0) * (x / len))
            };
            let reach = w.length() + 2.0 * (len + r0.max(r1)) + 1.0;
            let dl = delta(scale);
            // The t range with the point's axial coordinate in [lo, hi].
            let range = |lo: f64, hi: f64| {
                if du.abs() < 1e-300 {
                    if wu >= lo && wu <= hi { (0.0, reach) } else { (1.0, 0.0) }
                } else {
                    let (a, b) = ((lo - wu) / du, (hi - wu) / du);
                    (a.min(b).max(0.0), a.max(b).min(reach))
                }
            };
            let exact = range(0.0, len);
            let m = 4.0 * dl;
            let (outer, inner) = (range(-m, len + m), range(m, len - m));
            let v_exact = first_root(g, exact.0, exact.1, dl);
            let hits = |v: Verdict| matches!(v, Verdict::Hit(..));
            // A ray through the rim (s = 0 or len) within rounding may hit or miss.
            if (first_root(g, outer.0, outer.1, dl) != Verdict::Miss) != hits(first_root(g, inner.0, inner.1, dl)) {
                Verdict::Ambiguous
            } else {
                match v_exact {
                    Verdict::Hit(t, _) if (wu + t * du).abs() <= m || (wu + t * du - len).abs() <= m => Verdict::Ambiguous,
                    v => v,
                }
            }
        };
        if let Some(h) = &hit {
            c.ensure(Kind::Other, (0.0..=1.0).contains(&h.v) && (-1.0..=1.0).contains(&h.h), || format!("hit record v {} h {}", h.v, h.h));
            c.ensure(Kind::Other, h.normal.is_finite() && (h.normal.length() - 1.0).abs() < 1e-9, || format!("normal {:?}", h.normal));
        }
        check_ray(c, hit.map(|h| h.t), verdict, scale);
    }
}

/// Case: centre (3), radius, ray origin (3), ray direction (3).
#[derive(Debug)]
pub struct SphereStress;

impl Component for SphereStress {
    fn name(&self) -> &'static str {
        "ray–sphere"
    }
    fn other_name(&self) -> &'static str {
        "hit/miss or t ≠ reference"
    }
    fn applies(&self) -> [bool; 3] {
        [false, false, false]
    }
    fn arity(&self) -> usize {
        10
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let centre = draw_centre(rng);
        let r = draw::pick(draw::log_range(rng, 1e-5, 10.0), rng, 0.05, &[0.0]);
        let d = random_dir(rng);
        let (a, b) = d.orthonormal_basis();
        let phi = bcsdf::math::TAU * rng.uniform();
        let q = centre + (a * phi.cos() + b * phi.sin()) * (draw_h(rng) * r);
        // Origins outside, and (short distances) inside the sphere.
        let o = q - d * draw::log_range(rng, 1e-3 * r.max(1e-3), 1e3);
        [centre.x, centre.y, centre.z, r, o.x, o.y, o.z, d.x, d.y, d.z].to_vec()
    }
    fn check(&self, c_: &[f64], c: &mut Check<'_>) {
        let s = Sphere { center: v(&c_[0..3]), radius: c_[3] };
        let ray = Ray::new(v(&c_[4..7]), v(&c_[7..10]));
        let got = s.intersect(&ray, 0.0, f64::INFINITY);
        let w = ray.o - s.center;
        let scale = s.center.abs().max_component().max(ray.o.abs().max_component()) + s.radius;
        let g = |t: f64| (w + ray.d * t).length() - s.radius;
        let reach = w.length() + s.radius + 1.0;
        let dl = delta(scale);
        // Origin within rounding of the surface: t ≈ 0 either way.
        let verdict = if g(0.0).abs() <= 4.0 * dl { Verdict::Ambiguous } else { first_root(g, 0.0, reach, dl) };
        check_ray(c, got, verdict, scale);
    }
}
