//! Emitters: what they are, how next-event estimation chooses one, and how it samples a
//! direction toward it.
//!
//! Invariant: every light has a positive selection probability (see [`light_selection`]), and
//! MIS evaluates the same probabilities, so NEE with MIS stays unbiased.

use crate::geometry::{Ray, Sphere};
use bcsdf::math::{PI, TAU};
use bcsdf::{Rgb, Vec3};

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

/// A direction toward a light chosen by next-event estimation.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    pub wi: Vec3,
    pub radiance: Rgb,
    /// Solid-angle pdf of `wi` given the light (1 for a delta light).
    pub pdf: f64,
    /// Distance to the light (infinite for directional and environment lights).
    pub dist: f64,
    /// A directional light: no MIS.
    pub delta: bool,
}

/// The scene's lights with their NEE selection probabilities and the environment.
#[derive(Clone, Debug)]
pub struct LightSet {
    lights: Vec<Light>,
    prob: Vec<f64>,
    /// Cumulative `prob`, for sampling.
    cdf: Vec<f64>,
    /// Index of [`Light::Environment`] in `lights`, if any.
    env_light: Option<usize>,
    environment: Option<Environment>,
}

impl LightSet {
    /// `lights` (non-empty) with selection probabilities for a scene centred at `centre`.
    pub fn new(lights: Vec<Light>, environment: Option<Environment>, centre: Vec3) -> LightSet {
        let prob = light_selection(&lights, environment.as_ref(), centre);
        let mut cdf = Vec::with_capacity(prob.len());
        let mut acc = 0.0;
        for p in &prob {
            acc += p;
            cdf.push(acc);
        }
        let env_light = lights.iter().position(|l| matches!(l, Light::Environment));
        LightSet { lights, prob, cdf, env_light, environment }
    }

    pub fn lights(&self) -> &[Light] {
        &self.lights
    }
    pub fn environment(&self) -> Option<&Environment> {
        self.environment.as_ref()
    }
    /// Probability that NEE chooses light `i`.
    pub fn prob(&self, i: usize) -> f64 {
        self.prob[i]
    }
    /// Probability that NEE chooses the environment (0 without one).
    pub fn env_prob(&self) -> f64 {
        self.env_light.map_or(0.0, |i| self.prob[i])
    }

    /// The light NEE uses for a uniform `u` ∈ [0, 1).
    pub fn choose(&self, u: f64) -> usize {
        let nl = self.lights.len();
        let ul = u * self.cdf[nl - 1];
        self.cdf.partition_point(|&c| c <= ul).min(nl - 1)
    }

    /// A direction from `p` toward light `i` for two uniforms; None when `p` is inside a
    /// sphere light.
    pub fn sample(&self, i: usize, p: Vec3, u0: f64, u1: f64) -> Option<LightSample> {
        match &self.lights[i] {
            Light::Directional { to_light, irradiance } => Some(LightSample { wi: *to_light, radiance: *irradiance, pdf: 1.0, dist: f64::INFINITY, delta: true }),
            Light::Environment => {
                let wi = bcsdf::sampling::uniform_sphere(u0, u1);
                let env = self.environment.as_ref().expect("environment light without environment");
                Some(LightSample { wi, radiance: env.radiance(wi), pdf: 1.0 / (4.0 * PI), dist: f64::INFINITY, delta: false })
            }
            Light::Sphere { sphere, radiance } => sphere_cone(p, sphere.center, sphere.radius).map(|(pdf, cos_max, axis)| {
                let cos_t = 1.0 - u0 * (1.0 - cos_max);
                let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
                let phi = TAU * u1;
                let (t, b) = axis.orthonormal_basis();
                let wi = (t * (sin_t * phi.cos()) + b * (sin_t * phi.sin()) + axis * cos_t).normalized();
                let r = Ray::new(p, wi);
                let dist = sphere.intersect(&r, 0.0, f64::INFINITY).unwrap_or_else(|| ((sphere.center - p).length_squared() - sphere.radius * sphere.radius).max(0.0).sqrt());
                LightSample { wi, radiance: *radiance, pdf, dist, delta: false }
            }),
        }
    }
}

/// Solid angle pdf of cone-sampling a sphere seen from `p`, cos of the cone's half-angle and its
/// axis, or None when `p` is inside.
pub fn sphere_cone(p: Vec3, c: Vec3, r: f64) -> Option<(f64, f64, Vec3)> {
    let dv = c - p;
    let d2 = dv.length_squared();
    let r2 = r * r;
    if !(d2 > r2 * (1.0 + 1e-9)) {
        return None;
    }
    let sin2 = r2 / d2;
    let cos_max = (1.0 - sin2).max(0.0).sqrt();
    // 1 − cos θmax computed without cancellation.
    let one_minus = sin2 / (1.0 + cos_max);
    let pdf = 1.0 / (TAU * one_minus);
    Some((pdf, cos_max, dv / d2.sqrt()))
}
