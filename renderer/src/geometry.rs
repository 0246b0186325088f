//! Primitives and their exact ray intersections.
//!
//! Geometry is stored in `f32` (memory: a strand segment is 32 bytes) and intersected in `f64`
//! after re-centring the ray origin near the primitive, so thin fibers far from the origin keep
//! their precision.

use bcsdf::Vec3;

/// A ray with a unit direction.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub o: Vec3,
    pub d: Vec3,
}

impl Ray {
    pub fn new(o: Vec3, d: Vec3) -> Self {
        Self { o, d }
    }
    pub fn at(&self, t: f64) -> Vec3 {
        self.o + self.d * t
    }
}

/// One round segment of a strand: a truncated cone (a cylinder when `r0 == r1`) from `p0` with
/// radius `r0` to `p1` with radius `r1`. Only the lateral surface is intersected; consecutive
/// segments of a strand share their end points, so a strand is a closed tube up to the small
/// wedge-shaped gaps at its bends.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Segment {
    pub p0: [f32; 3],
    pub r0: f32,
    pub p1: [f32; 3],
    pub r1: f32,
}

pub fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::new(a[0] as f64, a[1] as f64, a[2] as f64)
}
pub fn f3(v: Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// `Vec3::new(v, v, v)`.
pub fn splat(v: f64) -> Vec3 {
    Vec3::new(v, v, v)
}

/// Entry and exit distances of `ray` through the box [lo, hi] (None when it misses the box or
/// the box lies behind the origin).
#[inline]
pub fn ray_box(ray: &Ray, lo: Vec3, hi: Vec3) -> Option<(f64, f64)> {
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

/// What a fiber hit reports besides its distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiberHit {
    pub t: f64,
    /// Unit fiber tangent (the segment axis, from root to tip).
    pub tangent: Vec3,
    /// Outward unit surface normal of the cone.
    pub normal: Vec3,
    /// Azimuthal offset h ∈ [−1, 1]: signed distance of the ray from the fiber axis, in units of
    /// the local radius, measured in the normal plane (sign: positive on the side of
    /// `d × tangent`). The far-field BCSDF integrates over h and does not read it; it is reported
    /// for near-field models and tests.
    pub h: f64,
    /// Position along the segment in [0, 1].
    pub v: f64,
}

impl Segment {
    pub fn new(p0: Vec3, r0: f64, p1: Vec3, r1: f64) -> Self {
        Self { p0: f3(p0), r0: r0 as f32, p1: f3(p1), r1: r1 as f32 }
    }

    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let r = self.r0.max(self.r1);
        let mut lo = [0f32; 3];
        let mut hi = [0f32; 3];
        for k in 0..3 {
            lo[k] = self.p0[k].min(self.p1[k]) - r;
            hi[k] = self.p0[k].max(self.p1[k]) + r;
        }
        (lo, hi)
    }

    pub fn max_radius(&self) -> f64 {
        self.r0.max(self.r1) as f64
    }

    /// Whether `p` lies strictly inside the segment's solid (within its radius of the axis, between
    /// its end planes), by a relative margin of 1e-9 so that points on its wall are outside.
    pub fn contains(&self, p: Vec3) -> bool {
        let (p0, p1) = (v3(self.p0), v3(self.p1));
        let axis = p1 - p0;
        let len2 = axis.length_squared();
        if !(len2 > 0.0) {
            return false;
        }
        let v = (p - p0).dot(axis) / len2;
        if !(v > 0.0 && v < 1.0) {
            return false;
        }
        let r = self.radius_at(v) * (1.0 - 1e-9);
        (p - (p0 + axis * v)).length_squared() < r * r
    }

    /// The radius at position `v` ∈ [0, 1] along the segment (clamped there).
    pub fn radius_at(&self, v: f64) -> f64 {
        self.r0 as f64 + (self.r1 as f64 - self.r0 as f64) * v.clamp(0.0, 1.0)
    }

    /// Nearest intersection of the lateral surface with `t ∈ (tmin, tmax)`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<FiberHit> {
        self.roots::<false>(ray, tmin, tmax)[0]
    }

    /// Both intersections of the lateral surface with `t ∈ (tmin, tmax)`, nearest first (a ray
    /// meets a cone's side at most twice); one solve instead of two calls to
    /// [`Self::intersect`].
    #[inline]
    pub fn intersect_both(&self, ray: &Ray, tmin: f64, tmax: f64) -> [Option<FiberHit>; 2] {
        self.roots::<true>(ray, tmin, tmax)
    }

    #[inline(always)]
    fn roots<const BOTH: bool>(&self, ray: &Ray, tmin: f64, tmax: f64) -> [Option<FiberHit>; 2] {
        let mut found = [None; 2];
        let p0 = v3(self.p0);
        let p1 = v3(self.p1);
        let (r0, r1) = (self.r0 as f64, self.r1 as f64);
        let axis = p1 - p0;
        // Every point of the cone lies within the larger radius of the axis line, so a ray whose
        // line passes farther from it misses: most segments a traversal tests are such misses,
        // and this rejects them without a square root or a division ((w·n)² > r²|n|², n = d × axis,
        // w from the axis to the ray's point nearest the segment's centre, so that the ray's
        // distance to the segment does not leak into w·n through the rounding of n). Rays within
        // 1e-6 rad of parallel to the axis, where n's own rounding matters, go to the exact test.
        // (The same re-centred origin as the exact solve below, which reuses it.)
        let r_max = r0.max(r1);
        let c = (p0 + p1) * 0.5;
        let mut tc = (c - ray.o).dot(ray.d);
        let w = ray.at(tc) - p0;
        let n = ray.d.cross(axis);
        let n2 = n.length_squared();
        if n2 > 1e-12 * axis.length_squared() {
            let wn = w.dot(n);
            if wn * wn > r_max * r_max * n2 * (1.0 + 1e-6) {
                return found;
            }
        }
        let len = axis.length();
        // Every point of the cone also lies within len/2 + r_max of its centre, so a ray whose
        // stretch (tmin, tmax) stays farther from the centre misses too: what a shadow ray leaving
        // a thick strand's wall mostly meets is its own strand's neighbours, behind it or beside
        // it, and segments whose axis line it passes near but whose ends it passes by (on the
        // vertex bench's walks a third of the candidates that pass the line test above).
        let e = ray.at(tc.max(tmin).min(tmax)) - c;
        let reach = 0.5 * len + r_max;
        if e.length_squared() > reach * reach * (1.0 + 1e-6) {
            return found;
        }
        // A zero-radius segment, or one shorter than a thousandth of its radius, has no lateral
        // surface: rounding alone would make a tangent zero-radius ray "hit", and a cone that
        // short is a flat disc without caps, a surface no strand is made of, whose hits depend
        // on the rounding of its f32 end points (`tests --bin stress`, ray–segment: five in 10⁷
        // against a brute-force reference). Grown and aggregated strands never come close: their
        // segments are longer than their radii.
        if !(len > 1e-3 * r_max) || !(r_max > 0.0) {
            return found;
        }
        let u = axis / len;
        let k = (r1 - r0) / len;
        let d = ray.d;
        let du = d.dot(u);
        // The origin re-centred at the point of the ray closest to the segment's centre (`w`).
        let from = |tc: f64| SegmentQuadratic::at(ray.at(tc) - p0, d, u, du, r0, k);
        let mut q = SegmentQuadratic::at(w, d, u, du, r0, k);
        // Near tangency (the two roots closer than rounding can separate: a ray grazing a
        // tapered tip within 1e-8 of its apex) the terms, of the size of the ray's offset from
        // the axis at that point, cancel in the discriminant. Solve again from the ray's closest
        // approach to the axis, where that offset is as small as the ray allows (`tests --bin
        // stress`, ray–segment: 2 of 10⁸ missed a hit the brute force found at a 1.6e-9 m radius).
        if q.disc.abs() < 1e-12 * q.b * q.b {
            let dp2 = q.dp.dot(q.dp);
            if dp2 > 1e-12 {
                let dt = -q.wp.dot(q.dp) / dp2;
                let s = q.wu + dt * du;
                if (-len..=2.0 * len).contains(&s) {
                    tc += dt;
                    q = from(tc);
                }
            }
        }
        let (w, wu) = (q.w, q.wu);
        let mut roots = [f64::NAN; 2];
        // `a` is accurate to its own magnitude (computed from the normal components), so the
        // quadratic's stable form serves down to a = 0: a near-parallel ray keeps its root cc/q
        // (a fixed threshold here put hits of rays within 1e-7 rad of the axis 1e-4 m off).
        if q.a == 0.0 {
            // Ray parallel to the cone's generator (or to a cylinder's axis): at most one root.
            if q.b.abs() < 1e-300 {
                return found;
            }
            roots[0] = -q.cc / q.b;
        } else {
            if q.disc < 0.0 {
                return found;
            }
            let sq = q.disc.sqrt();
            let h = -0.5 * (q.b + sq.copysign(q.b));
            let (x0, x1) = if h == 0.0 { (0.0, 0.0) } else { (h / q.a, q.cc / h) };
            roots = if x0 <= x1 { [x0, x1] } else { [x1, x0] };
        }
        for tl in roots {
            if !tl.is_finite() {
                continue;
            }
            let t = tc + tl;
            if !(t > tmin && t < tmax) {
                continue;
            }
            let s = wu + tl * du;
            if !(0.0..=len).contains(&s) {
                continue;
            }
            // Outward normal: radial direction tilted by the taper.
            let q = w + d * tl - u * s;
            let ql = q.length();
            let radial = if ql > 0.0 { q / ql } else { any_perpendicular(u) };
            let normal = (radial - u * k).normalized();
            let side = d.cross(u);
            let sl = side.length();
            let h = if sl > 1e-12 { (radial.dot(side / sl)).clamp(-1.0, 1.0) } else { 0.0 };
            let hit = Some(FiberHit { t, tangent: u, normal, h, v: s / len });
            if !BOTH {
                return [hit, None];
            }
            found[found[0].is_some() as usize] = hit;
        }
        found
    }
}

/// The ray–cone quadratic a t² + b t + cc = 0 from an origin at `w` (relative to p0), built
/// from the components normal to the axis: w·w − (w·u)² would cancel catastrophically for a thin
/// fiber (the error ε·|w|² over 2r put hits near a tapered tip 10⁻⁴ radii off the surface;
/// `tests --bin stress`, ray–segment).
struct SegmentQuadratic {
    w: Vec3,
    wu: f64,
    wp: Vec3,
    dp: Vec3,
    a: f64,
    b: f64,
    cc: f64,
    disc: f64,
}

impl SegmentQuadratic {
    #[inline]
    fn at(w: Vec3, d: Vec3, u: Vec3, du: f64, r0: f64, k: f64) -> Self {
        let wu = w.dot(u);
        let rr = r0 + k * wu;
        let (wp, dp) = (w - u * wu, d - u * du);
        let a = dp.dot(dp) - du * du * k * k;
        let b = 2.0 * (wp.dot(dp) - rr * k * du);
        let cc = wp.dot(wp) - rr * rr;
        Self { w, wu, wp, dp, a, b, cc, disc: b * b - 4.0 * a * cc }
    }
}

fn any_perpendicular(u: Vec3) -> Vec3 {
    u.orthonormal_basis().0
}

/// A triangle (single geometric normal from the winding; shading treats both sides alike).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Triangle {
    pub v: [[f32; 3]; 3],
}

impl Triangle {
    pub fn new(a: Vec3, b: Vec3, c: Vec3) -> Self {
        Self { v: [f3(a), f3(b), f3(c)] }
    }
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = self.v[0];
        let mut hi = self.v[0];
        for p in &self.v[1..] {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }
    pub fn normal(&self) -> Vec3 {
        let (a, b, c) = (v3(self.v[0]), v3(self.v[1]), v3(self.v[2]));
        let n = (b - a).cross(c - a);
        let l = n.length();
        if l > 0.0 { n / l } else { Vec3::Z }
    }
    pub fn area(&self) -> f64 {
        let (a, b, c) = (v3(self.v[0]), v3(self.v[1]), v3(self.v[2]));
        0.5 * (b - a).cross(c - a).length()
    }
    /// Möller–Trumbore, double precision.
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<f64> {
        let (a, b, c) = (v3(self.v[0]), v3(self.v[1]), v3(self.v[2]));
        let e1 = b - a;
        let e2 = c - a;
        let p = ray.d.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-300 {
            return None;
        }
        let inv = 1.0 / det;
        let s = ray.o - a;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = s.cross(e1);
        let v = ray.d.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let t = e2.dot(q) * inv;
        (t > tmin && t < tmax).then_some(t)
    }
}

/// A sphere (surface or light).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    pub center: Vec3,
    pub radius: f64,
}

impl Sphere {
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let r = self.radius;
        (f3(self.center - Vec3::new(r, r, r)), f3(self.center + Vec3::new(r, r, r)))
    }
    /// Nearest root in `(tmin, tmax)`, computed from the re-centred origin.
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<f64> {
        let tc = (self.center - ray.o).dot(ray.d);
        let q = ray.at(tc) - self.center;
        let h2 = self.radius * self.radius - q.dot(q);
        if h2 < 0.0 {
            return None;
        }
        let h = h2.sqrt();
        [tc - h, tc + h].into_iter().find(|&t| t > tmin && t < tmax)
    }
}

/// An infinite plane through `point` with unit `normal` (finite planes become two triangles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub point: Vec3,
    pub normal: Vec3,
}

impl Plane {
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<f64> {
        let dn = ray.d.dot(self.normal);
        if dn.abs() < 1e-300 {
            return None;
        }
        let t = (self.point - ray.o).dot(self.normal) / dn;
        (t > tmin && t < tmax).then_some(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, eps: f64) -> bool {
        (a - b).abs() <= eps
    }

    /// A case printed by `cargo run -p tests --bin stress` (ray–segment): p0, p1, r0, r1, ray
    /// origin and direction as f64 bit patterns.
    fn replay(hex: &str) -> (Segment, Ray) {
        let v: Vec<f64> = hex.split(',').map(|h| f64::from_bits(u64::from_str_radix(h, 16).unwrap())).collect();
        let p = |i: usize| Vec3::new(v[i], v[i + 1], v[i + 2]);
        (Segment::new(p(0), v[6], p(3), v[7]), Ray::new(p(8), p(11)))
    }

    /// Signed distance of `x` from the segment's lateral surface (exact up to f64 rounding of
    /// the normal component, which carries no cancellation here).
    fn surface_distance(s: &Segment, x: Vec3) -> f64 {
        let (p0, p1) = (v3(s.p0), v3(s.p1));
        let u = (p1 - p0).normalized();
        let len = (p1 - p0).length();
        let q = x - p0;
        let a = q.dot(u);
        (q - u * a).length() - (s.r0 as f64 + (s.r1 - s.r0) as f64 * a / len)
    }

    #[test]
    fn stress_regressions_hit_points_lie_on_the_surface() {
        // A cone tapering to 0: w·w − (w·u)² cancelled and put the hit 7.8e-11 m (1e-4 of the
        // local radius) off the surface.
        let (s, ray) = replay("bfe9690f40000000,3feab5be00000000,3fe0c507c0000000,bff4f5b820000000,3ff6027300000000,3fdb0acf60000000,3ee7d31260000000,0000000000000000,bff471b12716ad59,3ff584aeeffa3f96,3fdb805af4405970,bfdd30ec2c0eab9d,bfe8f640bbb8a13d,bfdb69cd8c9bac18");
        let h = s.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        // Now ~1e-13 m: the residual ε·|w⊥|²/2r of any quadratic solver at this radius.
        assert!(surface_distance(&s, ray.at(h.t)).abs() < 1e-12, "{}", surface_distance(&s, ray.at(h.t)));
        // A ray 1.2e-7 rad off a cone's axis fell into the linear branch (|a| < 1e-14) and hit
        // 1.4e-4 m past the surface.
        let (s, ray) = replay("bfedd21920000000,bfe3b08000000000,bfecf6c2a0000000,bfe7059b80000000,bfd61f0c40000000,bff4f81680000000,3eead18e40000000,3eeaa7bfe0000000,bfe6e7612ade2883,bfd5d2281bd07fd7,bff514e5b736d43b,bfd9984c85740748,bfe03dfcb8e613ca,3fe86bf2a2a12afa");
        let h = s.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        assert!((h.t - 1.1671203167595016e-2).abs() < 1e-9, "t = {}", h.t);
        // A ray parallel to a cylinder, 1.4e-13 m outside it: no hit.
        let (s, ray) = replay("bfa08c56c0000000,3fe965ffa0000000,3fdfa9fd40000000,bfdd17ec80000000,3fdaec3bc0000000,3fdc87b700000000,3f2248fa40000000,3f2248fa40000000,bfb25a8ef88dcf7e,3fe847caa9b1a90f,3fdf6051ac45cc1b,bfe7e465d51cf0ca,bfe51b489387cc98,bfb62a31177653f2");
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
        // Zero radius: a tangent ray "hit" through rounding of the discriminant.
        let (s, ray) = replay("bfee422420000000,bfeead5000000000,3fc3fe7c60000000,bfee414700000000,bfeeb00ae0000000,3fc3ee7f80000000,0000000000000000,0000000000000000,bfe7cdf7057bbfc1,bff0d2991cecfd39,3fd0d75cfc9f2ee2,bfea3115d1e43da5,3fd817b9d6037848,bfdbc6b1281825d6");
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
    }

    #[test]
    fn cylinder_analytic_hit() {
        // Cylinder along x, radius 0.5; ray along -z from z=5 at offset y=0.3.
        let s = Segment::new(Vec3::new(-1.0, 0.0, 0.0), 0.5, Vec3::new(1.0, 0.0, 0.0), 0.5);
        let ray = Ray::new(Vec3::new(0.2, 0.3, 5.0), Vec3::new(0.0, 0.0, -1.0));
        let hit = s.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        let expect = 5.0 - (0.25f64 - 0.09).sqrt();
        assert!(close(hit.t, expect, 1e-6), "{} vs {expect}", hit.t);
        assert!(close(hit.tangent.x, 1.0, 1e-12));
        assert!(close(hit.h.abs(), 0.6, 1e-6), "h = {}", hit.h);
        assert!(close(hit.normal.length(), 1.0, 1e-12));
        assert!(hit.normal.z > 0.0);
        // Past the end caps: miss.
        let ray = Ray::new(Vec3::new(1.2, 0.0, 5.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
        // Outside the radius: miss.
        let ray = Ray::new(Vec3::new(0.0, 0.51, 5.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
        // tmax before the surface: miss.
        let ray = Ray::new(Vec3::new(0.0, 0.0, 5.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.intersect(&ray, 0.0, 4.0).is_none());
        assert!(close(s.intersect(&ray, 0.0, 4.6).unwrap().t, 4.5, 1e-6));
    }

    #[test]
    fn both_roots_in_one_solve() {
        let s = Segment::new(Vec3::new(-1.0, 0.0, 0.0), 0.5, Vec3::new(1.0, 0.0, 0.0), 0.3);
        let mut rng = bcsdf::sampling::Rng::new(8);
        let (mut two, mut one) = (0, 0);
        for _ in 0..20_000 {
            let o = Vec3::new(3.0 * rng.uniform() - 1.5, 2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0);
            let ray = Ray::new(o, bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform()));
            let tmax = if rng.uniform() < 0.5 { f64::INFINITY } else { 2.0 * rng.uniform() };
            let [first, second] = s.intersect_both(&ray, 0.0, tmax);
            // The first is `intersect`'s hit bit for bit; the second is the next root after it.
            assert_eq!(first.map(|h| h.t), s.intersect(&ray, 0.0, tmax).map(|h| h.t));
            if let (Some(a), Some(b)) = (first, second) {
                two += 1;
                assert!(a.t < b.t && b.t < tmax);
                let next = s.intersect(&ray, a.t * (1.0 + 1e-9) + 1e-12, tmax).unwrap();
                assert!(close(next.t, b.t, 1e-9), "{} vs {}", next.t, b.t);
                // A ray that enters the cone leaves it on the other side.
                assert!(a.normal.dot(ray.d) < 0.0 && b.normal.dot(ray.d) > 0.0);
            } else {
                assert!(second.is_none());
                one += first.is_some() as usize;
                if let Some(a) = first {
                    assert!(s.intersect(&ray, a.t * (1.0 + 1e-9) + 1e-12, tmax).is_none());
                }
            }
        }
        assert!(two > 500 && one > 500, "{two} rays with two roots, {one} with one");
    }

    #[test]
    fn a_stretch_of_the_ray_keeps_exactly_the_roots_of_its_line_within_it() {
        // The rejection by the bounding sphere depends on (tmin, tmax); the roots do not. So the
        // roots found on a stretch must be those of the whole line inside it, bit for bit: thick
        // and thin, tapered segments, rays from anywhere and from their walls (where shadow rays
        // start), stretches that cut a root off at either end, empty and inverted stretches.
        let mut rng = bcsdf::sampling::Rng::new(21);
        let mut u = || rng.uniform();
        let (mut kept, mut cut) = (0, 0);
        for case in 0..40_000 {
            let p0 = Vec3::new(u() - 0.5, u() - 0.5, u() - 0.5);
            let len = if case % 2 == 0 { 0.05 + u() } else { 2.0 * u() + 0.01 };
            let axis = bcsdf::sampling::uniform_sphere(u(), u());
            let (r0, r1) = (0.6 * u() * len + 1e-4, 0.6 * u() * len);
            let s = Segment::new(p0, r0, p0 + axis * len, r1);
            let d = bcsdf::sampling::uniform_sphere(u(), u());
            let o = if case % 3 == 0 {
                // On the wall (up to the f32 rounding of the segment).
                let (t0, t1) = axis.orthonormal_basis();
                let (sa, ca) = (std::f64::consts::TAU * u()).sin_cos();
                let radial = t0 * ca + t1 * sa;
                let v = u();
                p0 + axis * (v * len) + radial * s.radius_at(v)
            } else {
                Vec3::new(3.0 * u() - 1.5, 3.0 * u() - 1.5, 3.0 * u() - 1.5)
            };
            let ray = Ray::new(o, d);
            let line = s.intersect_both(&ray, f64::NEG_INFINITY, f64::INFINITY);
            let (tmin, tmax) = match case % 4 {
                0 => (0.0, f64::INFINITY),
                1 => (0.0, 3.0 * u()),
                2 => (u() - 0.5, u() * 2.0),
                _ => (2.0 * u() - 1.0, 2.0 * u() - 1.0),
            };
            let want: Vec<f64> = line.iter().flatten().map(|h| h.t).filter(|&t| t > tmin && t < tmax).collect();
            let got: Vec<f64> = s.intersect_both(&ray, tmin, tmax).iter().flatten().map(|h| h.t).collect();
            assert_eq!(got, want, "case {case}: {s:?} {ray:?} ({tmin}, {tmax})");
            kept += want.len();
            cut += line.iter().flatten().count() - want.len();
        }
        assert!(kept > 5_000 && cut > 5_000, "{kept} roots kept, {cut} cut off");
    }

    #[test]
    fn cone_analytic_hit() {
        // Cone along x from radius 1 at x=0 to radius 0.5 at x=1; at x=0.5 the radius is 0.75.
        let s = Segment::new(Vec3::ZERO, 1.0, Vec3::X, 0.5);
        let ray = Ray::new(Vec3::new(0.5, 10.0, 0.0), Vec3::new(0.0, -1.0, 0.0));
        let hit = s.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        assert!(close(hit.t, 10.0 - 0.75, 1e-6), "{}", hit.t);
        // The normal tilts toward +x (the cone narrows toward +x): n ∝ (0.5, 1, 0).
        let n = Vec3::new(0.5, 1.0, 0.0).normalized();
        assert!(close(hit.normal.dot(n), 1.0, 1e-6), "{:?}", hit.normal);
        assert!(close(hit.v, 0.5, 1e-6));
    }

    #[test]
    fn grazing_rays() {
        let s = Segment::new(Vec3::new(-1.0, 0.0, 0.0), 0.5, Vec3::new(1.0, 0.0, 0.0), 0.5);
        // Tangent ray (offset exactly r): touches (double root) or misses, never NaN.
        let ray = Ray::new(Vec3::new(0.0, 0.5 - 1e-9, 5.0), Vec3::new(0.0, 0.0, -1.0));
        let hit = s.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        assert!(close(hit.t, 5.0, 1e-3) && hit.h.abs() > 0.999, "{hit:?}");
        let ray = Ray::new(Vec3::new(0.0, 0.5 + 1e-9, 5.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
        // Ray along the axis, inside and outside: the lateral surface is never hit.
        let ray = Ray::new(Vec3::new(-5.0, 0.1, 0.0), Vec3::X);
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
        let ray = Ray::new(Vec3::new(-5.0, 0.7, 0.0), Vec3::X);
        assert!(s.intersect(&ray, 0.0, f64::INFINITY).is_none());
        // Nearly parallel ray entering through the lateral surface.
        let d = Vec3::new(1.0, -1e-3, 0.0).normalized();
        let ray = Ray::new(Vec3::new(-1.0, 0.5005, 0.0), d);
        let hit = s.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        assert!(close(hit.t, 0.5, 1e-3), "{}", hit.t);
        // A far-away ray still resolves a thin fiber.
        let thin = Segment::new(Vec3::new(-1e-3, 100.0, 0.0), 1e-5, Vec3::new(1e-3, 100.0, 0.0), 1e-5);
        let ray = Ray::new(Vec3::new(0.0, 0.0, 0.0), Vec3::Y);
        let hit = thin.intersect(&ray, 0.0, f64::INFINITY).unwrap();
        assert!(close(hit.t, 100.0 - 1e-5, 1e-9), "{}", hit.t);
    }

    #[test]
    fn rays_starting_on_the_surface() {
        let s = Segment::new(Vec3::new(-1.0, 0.0, 0.0), 0.5, Vec3::new(1.0, 0.0, 0.0), 0.5);
        let p = Vec3::new(0.0, 0.0, 0.5);
        // Outward: no hit beyond the origin (with tmin = 0 the root at t≈0 may only appear ≤ 1e-9).
        let ray = Ray::new(p, Vec3::new(0.3, 0.2, 1.0).normalized());
        if let Some(h) = s.intersect(&ray, 0.0, f64::INFINITY) {
            assert!(h.t < 1e-9, "{h:?}");
        }
        // Inward: the exit point on the far side is the only hit past a tiny tmin.
        let ray = Ray::new(p, Vec3::new(0.0, 0.0, -1.0));
        let h = s.intersect(&ray, 1e-9, f64::INFINITY).unwrap();
        assert!(close(h.t, 1.0, 1e-6));
    }

    #[test]
    fn triangle_sphere_plane() {
        let tri = Triangle::new(Vec3::ZERO, Vec3::X, Vec3::Y);
        let ray = Ray::new(Vec3::new(0.25, 0.25, 1.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(close(tri.intersect(&ray, 0.0, 10.0).unwrap(), 1.0, 1e-12));
        let ray = Ray::new(Vec3::new(0.75, 0.75, 1.0), Vec3::new(0.0, 0.0, -1.0));
        assert!(tri.intersect(&ray, 0.0, 10.0).is_none());
        assert!(close(tri.area(), 0.5, 1e-12));
        let sph = Sphere { center: Vec3::new(0.0, 0.0, -5.0), radius: 1.0 };
        let ray = Ray::new(Vec3::ZERO, Vec3::new(0.0, 0.0, -1.0));
        assert!(close(sph.intersect(&ray, 0.0, 100.0).unwrap(), 4.0, 1e-12));
        assert!(close(sph.intersect(&ray, 4.5, 100.0).unwrap(), 6.0, 1e-12));
        let pl = Plane { point: Vec3::new(0.0, -1.0, 0.0), normal: Vec3::Y };
        let ray = Ray::new(Vec3::ZERO, Vec3::new(0.0, -1.0, 1.0).normalized());
        assert!(close(pl.intersect(&ray, 0.0, 100.0).unwrap(), 2f64.sqrt(), 1e-12));
    }
}
