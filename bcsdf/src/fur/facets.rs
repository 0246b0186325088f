//! One quadrature node's unscattered path through the tilted cuticle scales.
//!
//! The scales tilt the surface normal by α along the axis: n = cos α r̂ + sin α x̂ (x the fiber
//! axis). Yan et al.'s model, like Marschner's, keeps only the lobes' longitudinal shift from that
//! tilt and takes every Fresnel factor at the untilted angle, cos θ cos γ, which is even in θ. A
//! physical fiber is not: for α > 0, light from θ > 0 meets the facets more steeply than light
//! from θ < 0, and each facet is a small prism for what it lets through. Against
//! the brute-force fiber (`simulator fiber`) that was the whole of the unscattered lobes' error at
//! |θ| ≥ 30°: R of `red-fox` 0.228 (−60°) and 0.162 (+60°) where the model gave 0.192 at both
//! (docs/single-fiber-model.md, "Checked against a physical fiber", the tilt).
//!
//! So each node follows its path exactly: the entry at offset h, refraction at the tilted normal,
//! the chord to the next wall, and the reflection or refraction there at that wall's tilted
//! normal, twice. The path gives the three reflectances its lobes' energies are made of, and the
//! azimuths at which R, TT and TRT leave (the centres of their azimuthal lobes); it goes on wall
//! by wall for the higher orders ([`later_walls`]), whose light the tilt can trap. The absorption
//! along the chords stays the untilted one (the tilt turns the refracted ray by less than α).
//!
//! Two rules for grazing light, shared with the ground truth (`simulator::fiber::trace` reflects
//! and refracts through [`reflect_off_facet`] and [`refract_through_facet`]), so that both describe
//! one fiber:
//! - A facet met from behind (the tilted normal faces away from the light, at grazing offsets or
//!   within α of the poles) reflects all of it, the limit of Fresnel at grazing incidence. This
//!   keeps every reflectance continuous in h and θ; taking the untilted normal there instead made
//!   f₁ jump by up to 0.2 where the facet turned away, and the fixed quadrature nodes aliased that
//!   jump into R energies that zig-zagged by 0.03 per quarter degree near the poles.
//! - A reflected or refracted direction that the tilt sends to the wrong side of the wall is taken
//!   at the untilted normal instead. Without a rule, tilted R at grazing offsets turned back into
//!   the cylinder and `example-b` at −60° read 0.43 rel-L2 instead of 0.10. This one is not
//!   continuous where the tilted direction turns tangent: R's exit azimuth jumps there, by up to
//!   π/2 within 2α of the poles, faster in θ_o than the table rows follow (the tabulation bound
//!   is looser there). Sending such light along the wall instead, which is continuous, put it at
//!   azimuths where the R cone's latitude is not its own: `example-b` at −60° read 0.20.
//!
//! Untilted, the path is the model's Bravais geometry to rounding: every reflectance is
//! f(cos θ cos γ) and every azimuth the node's −2γ_i, 2γ_t − 2γ_i + π, 4γ_t − 2γ_i.

use crate::fresnel::{cos_outside, cuticle_reflectance, refract};
use crate::math::{safe_sqrt, wrap_angle};
use crate::{FiberParams, Vec3};

/// What one node's unscattered path meets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct FacetPath {
    /// Reflectance at the entry (R's energy), then at the second and the third wall from inside
    /// (1 beyond the critical angle).
    pub(super) reflectance: [f64; 3],
    /// Relative azimuths at which R, TT and TRT leave, in (−π, π]; None for a direction along the
    /// axis, which has none (light arriving exactly along the axis, θ = ±π/2).
    pub(super) exit_azimuth: [Option<f64>; 3],
    /// Sines of the latitudes at which R, TT and TRT leave.
    pub(super) exit_sin: [f64; 3],
    /// Where the light TRT leaves behind is, and where it goes: the third wall's hit point and
    /// the direction reflected there, for [`later_walls`].
    pub(super) after_trt: (Vec3, Vec3),
}

/// The scales' normal where the untilted one is the radial `r`: leaning by α toward +x.
fn tilted_normal(p: &FiberParams, r: Vec3) -> Vec3 {
    let (sa, ca) = p.alpha.sin_cos();
    r * ca + Vec3::X * sa
}

/// One event at the next wall, from inside, of light at `q` (on the boundary) going `t`.
struct Wall {
    /// The wall's reflectance (1 beyond the critical angle).
    f: f64,
    /// Its hit point.
    q: Vec3,
    /// The direction reflected there.
    back: Vec3,
    /// The tilted facet's normal there and the untilted one (outward).
    normal: Vec3,
    radial: Vec3,
}

impl Wall {
    fn next(p: &FiberParams, q: Vec3, t: Vec3) -> Self {
        let a = t.y * t.y + t.z * t.z;
        // A direction along the axis never meets a wall again: all of it stays inside.
        if !(a > 1e-300) {
            return Self { f: 1.0, q, back: t, normal: radial(q), radial: radial(q) };
        }
        let q2 = q + t * (-2.0 * (q.y * t.y + q.z * t.z) / a);
        let r = radial(q2);
        let n = tilted_normal(p, r);
        let c = t.dot(n).clamp(0.0, 1.0);
        let back = reflect_off_facet(t, -n, c, -r).0.normalized();
        Self { f: reflectance_inside(p, c), q: q2, back, normal: n, radial: r }
    }

    /// The direction in which light arriving along `t` leaves through this wall.
    fn leaving(&self, p: &FiberParams, t: Vec3) -> Vec3 {
        refract_through_facet(t, -self.normal, -self.radial, p.eta).0
    }
}

/// The reflectances of the walls after TRT's (the fourth, fifth, …), each at its own tilted
/// facet: the higher orders' path. Untilted every one is f(cos θ cos γ), as every wall before;
/// tilted, each reflection moves the ray's axial cosine by −2 (d·n) sin α, so light the third
/// wall reflected totally is driven steeper and stays inside (guided along the fiber).
pub(super) fn later_walls(p: &FiberParams, after_trt: (Vec3, Vec3)) -> impl Iterator<Item = f64> + '_ {
    let mut at = after_trt;
    std::iter::from_fn(move || {
        let wall = Wall::next(p, at.0, at.1);
        at = (wall.q, wall.back);
        Some(wall.f)
    })
}

/// A direction's relative azimuth in the model's convention (the R centre of an untilted fiber at
/// offset sin γ is −2γ).
fn azimuth(w: Vec3) -> Option<f64> {
    (w.y.hypot(w.z) > 1e-12).then(|| wrap_angle(-w.z.atan2(w.y)))
}

/// Reflection of unit `v` off a facet whose unit normal `n` faces it, at `cos` = −v·n clamped to
/// [0, 1] by the caller (0 for a facet met from behind). `wall` is the cylinder's own normal on the
/// side the light meets it from: a reflection the tilt sends across the wall is taken at `wall`
/// instead, and the flag says so. The model's facet paths and the physical fiber both reflect
/// here, so that they describe one fiber.
pub fn reflect_off_facet(v: Vec3, n: Vec3, cos: f64, wall: Vec3) -> (Vec3, bool) {
    let out = v + n * (2.0 * cos);
    if out.dot(wall) < 0.0 { (v - wall * (2.0 * v.dot(wall)), true) } else { (out, false) }
}

/// Refraction of unit `v` through a facet whose unit normal `n` faces it, index ratio
/// n_incident / n_transmitted, on a wall whose own normal on the incident side is `wall`. A
/// direction the tilt sends back to the incident side (or total internal reflection at the facet)
/// is taken at `wall` instead, and straight on if that too reflects totally; the flag says so.
pub fn refract_through_facet(v: Vec3, n: Vec3, wall: Vec3, ratio: f64) -> (Vec3, bool) {
    match refract(v, n, ratio) {
        Some(t) if t.dot(wall) < 0.0 => (t, false),
        _ => (refract(v, wall, ratio).filter(|t| t.dot(wall) < 0.0).unwrap_or(v), true),
    }
}

/// Outward radial unit vector of a cylinder along x at a point on it (+y on the axis).
pub fn radial(q: Vec3) -> Vec3 {
    let r = (q.y * q.y + q.z * q.z).sqrt();
    if r > 0.0 { Vec3::new(0.0, q.y / r, q.z / r) } else { Vec3::Y }
}

/// The cuticle's reflectance for light meeting it from inside at `cos_in` to its normal.
fn reflectance_inside(p: &FiberParams, cos_in: f64) -> f64 {
    cuticle_reflectance(cos_outside(cos_in, p.eta), p.eta, p.layers)
}

/// The path of light arriving from direction (sin θ_o, cos θ_o) in the normal plane's frame at
/// offset `h` ∈ [−1, 1]. Finite for every finite input, θ = ±π/2 and h = ±1 included.
pub(super) fn follow(p: &FiberParams, sin_o: f64, cos_o: f64, h: f64) -> FacetPath {
    let h = h.clamp(-1.0, 1.0);
    let d = Vec3::new(-sin_o, -cos_o, 0.0);
    let q1 = Vec3::new(0.0, safe_sqrt(1.0 - h * h), h);
    let r1 = radial(q1);
    let n1 = tilted_normal(p, r1);
    let c1 = (-d.dot(n1)).clamp(0.0, 1.0);
    let (out_r, _) = reflect_off_facet(d, n1, c1, r1);
    let (t1, _) = refract_through_facet(d, n1, r1, 1.0 / p.eta);

    let second = Wall::next(p, q1, t1);
    let third = Wall::next(p, second.q, second.back);
    let (out_tt, out_trt) = (second.leaving(p, t1), third.leaving(p, second.back));
    FacetPath {
        reflectance: [cuticle_reflectance(c1, p.eta, p.layers), second.f, third.f],
        exit_azimuth: [azimuth(out_r), azimuth(out_tt), azimuth(out_trt)],
        exit_sin: [out_r.x, out_tt.x, out_trt.x],
        after_trt: (third.q, third.back),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{PI, TAU, safe_asin};

    fn same_angle(a: f64, b: f64) -> bool {
        wrap_angle(a - b).abs() < 1e-9
    }

    #[test]
    fn untilted_it_is_the_bravais_geometry() {
        // Against the model's closed forms: f at cos θ cos γ for every event, and the centres of
        // the projected index η′ = √(η² − sin²θ) / cos θ.
        for name in ["red-fox", "dark", "example-b", "lossless"] {
            let p = FiberParams { alpha: 0.0, ..FiberParams::preset(name).unwrap() };
            for theta in [-1.55f64, -1.0, -0.3, 0.0, 0.4, 1.2, 1.5] {
                let (s, c) = theta.sin_cos();
                let eta_p = crate::fresnel::projected_index(p.eta, s, c);
                for h in [-0.999, -0.7, -0.2, 0.0, 0.35, 0.8, 0.995] {
                    let path = follow(&p, s, c, h);
                    let (gi, gt) = (safe_asin(h), safe_asin(h / eta_p));
                    let f = cuticle_reflectance(c * gi.cos(), p.eta, p.layers);
                    for (k, fk) in path.reflectance.iter().enumerate() {
                        assert!((fk - f).abs() < 1e-9, "{name} θ {theta} h {h}: f{} {fk} against {f}", k + 1);
                    }
                    for (k, fk) in later_walls(&p, path.after_trt).take(40).enumerate() {
                        assert!((fk - f).abs() < 1e-9, "{name} θ {theta} h {h}: f{} {fk} against {f}", k + 4);
                    }
                    // Every lobe leaves on the specular cone.
                    for (k, x) in path.exit_sin.iter().enumerate() {
                        assert!((x + s).abs() < 1e-9, "{name} θ {theta} h {h}: lobe {k} leaves at sin θ = {x}, not {}", -s);
                    }
                    let centres = [-2.0 * gi, 2.0 * gt - 2.0 * gi + PI, 4.0 * gt - 2.0 * gi + TAU];
                    for (k, (&a, &b)) in path.exit_azimuth.iter().zip(&centres).enumerate() {
                        let a = a.unwrap();
                        assert!(same_angle(a, b), "{name} θ {theta} h {h}: lobe {k} leaves at {a}, the model's centre is {b}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_tilt_makes_reflection_odd_in_theta() {
        // R at the tilted facet is the Fresnel factor at cos α cos θ cos γ + sin α sin θ: larger
        // for light from the tip's side (θ < 0 here, where R leaves toward 2α − θ), smaller from
        // the root's, and the ±h pair is mirror-symmetric.
        let p = FiberParams::preset("red-fox").unwrap();
        assert!(p.alpha > 0.0);
        for theta in [0.3f64, 0.8, 1.2] {
            let (s, c) = theta.sin_cos();
            for h in [0.0, 0.4, 0.9] {
                let plus = follow(&p, s, c, h);
                let minus = follow(&p, -s, c, h);
                let cos_facet = |s: f64| (p.alpha.cos() * c * safe_asin(h).cos() + p.alpha.sin() * s).clamp(0.0, 1.0);
                assert!((plus.reflectance[0] - cuticle_reflectance(cos_facet(s), p.eta, p.layers)).abs() < 1e-12);
                assert!(minus.reflectance[0] > plus.reflectance[0], "θ {theta} h {h}: {minus:?} {plus:?}");
                let mirrored = follow(&p, s, c, -h);
                for k in 0..3 {
                    assert!((mirrored.reflectance[k] - plus.reflectance[k]).abs() < 1e-12);
                    assert!(same_angle(mirrored.exit_azimuth[k].unwrap(), -plus.exit_azimuth[k].unwrap()));
                }
            }
        }
    }

    #[test]
    fn every_edge_stays_finite_and_in_range() {
        for name in ["red-fox", "example-b", "dark", "light", "lossless"] {
            for alpha in [-0.5, -0.1, 0.0, 0.1, 0.5] {
                let p = FiberParams { alpha, ..FiberParams::preset(name).unwrap() };
                for theta in [-PI / 2.0, -1.5707, -1.0, 0.0, 1.0, 1.5707, PI / 2.0] {
                    let (s, c) = (theta.sin(), theta.cos().max(0.0));
                    for h in [-1.0, -0.999_999, -0.5, 0.0, 0.5, 0.999_999, 1.0] {
                        let path = follow(&p, s, c, h);
                        assert!(path.reflectance.iter().all(|f| (0.0..=1.0).contains(f)), "{name} α {alpha} θ {theta} h {h}: {path:?}");
                        assert!(path.exit_azimuth.iter().flatten().all(|a| a.is_finite() && a.abs() <= PI), "{name} α {alpha} θ {theta} h {h}: {path:?}");
                        assert!(path.exit_sin.iter().all(|x| (-1.0..=1.0).contains(x)), "{name} α {alpha} θ {theta} h {h}: {path:?}");
                        assert!(later_walls(&p, path.after_trt).take(64).all(|f| (0.0..=1.0).contains(&f)), "{name} α {alpha} θ {theta} h {h}: later walls");
                    }
                }
            }
        }
    }

    #[test]
    fn tilted_walls_keep_what_the_third_one_reflects_totally() {
        // Clear red-fox fur at 60°: the physical fiber lets out none of the light its third wall
        // reflects totally (docs/single-fiber-model.md, "The higher orders' path"): each later
        // wall reflects it totally too, where the untilted walls' series let out 1 − f at each.
        let p = FiberParams { kappa: 0.0, ..FiberParams::preset("red-fox").unwrap() };
        let (s, c) = std::f64::consts::FRAC_PI_3.sin_cos();
        let (mut trapped, mut nodes) = (0, 0);
        for k in 0..200 {
            let h = -0.995 + 1.99 * k as f64 / 199.0;
            let path = follow(&p, s, c, h);
            let walls: Vec<f64> = later_walls(&p, path.after_trt).take(24).collect();
            assert!(walls.iter().all(|f| f.is_finite() && (0.0..=1.0).contains(f)), "h {h}: {walls:?}");
            if path.reflectance[2] == 1.0 {
                trapped += 1;
                assert!(walls.iter().all(|&f| f == 1.0), "h {h}: the third wall reflected all of it, later ones {walls:?}");
            }
            nodes += 1;
        }
        assert!(trapped > nodes / 2, "{trapped} of {nodes} offsets trapped at the third wall");
    }
}
