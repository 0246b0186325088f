//! The ten single-fiber parameters, their valid ranges, the training domain and named presets.
//!
//! Two ranges are kept per parameter, both as data in [`PARAM_SPECS`]:
//! - the *valid* range: what the physics accepts. [`FiberParams::new`] rejects anything outside it
//!   with an error naming the parameter; nothing is clamped silently.
//! - the *domain*: the box the simulator samples, the trainer normalises with and the inference
//!   kernel clamps to. It covers the published example sets with some margin.
//!
//! Angles are radians. Coefficients are per unit fiber radius.

use crate::math::Rgb;
use thiserror::Error;

/// Number of single-fiber parameters (the first network inputs).
pub const FIBER_PARAM_COUNT: usize = 10;

/// One parameter's name, meaning and ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamSpec {
    /// Identifier used in files, flags and error messages.
    pub name: &'static str,
    /// Symbol as in docs/model.md §1.1.
    pub symbol: &'static str,
    pub meaning: &'static str,
    /// Inclusive physical validity range.
    pub valid: (f64, f64),
    /// Inclusive training / inference domain (a sub-box of `valid`).
    pub domain: (f64, f64),
}

/// The ten parameters in the order of docs/model.md §1.1 and the network input vector:
/// κ, η, α, β_m, β_n, σ_c,a, σ_m,a, σ_m,s, g, l.
pub const PARAM_SPECS: [ParamSpec; FIBER_PARAM_COUNT] = [
    ParamSpec { name: "kappa", symbol: "κ", meaning: "medulla radius relative to the fiber radius", valid: (0.0, 0.999), domain: (0.0, 0.95) },
    ParamSpec { name: "eta", symbol: "η", meaning: "refractive index of cortex and medulla", valid: (1.0001, 3.0), domain: (1.4, 1.7) },
    ParamSpec { name: "alpha", symbol: "α", meaning: "cuticle scale tilt (rad)", valid: (-0.5, 0.5), domain: (0.0, 0.15) },
    ParamSpec { name: "beta_m", symbol: "β_m", meaning: "longitudinal roughness (rad, stdev.)", valid: (MIN_ROUGHNESS, 1.5), domain: (0.05, 0.5) },
    ParamSpec { name: "beta_n", symbol: "β_n", meaning: "azimuthal roughness (rad, stdev.)", valid: (MIN_ROUGHNESS, 1.5), domain: (0.05, 0.6) },
    ParamSpec { name: "sigma_ca", symbol: "σ_c,a", meaning: "cortex absorption (per radius, per RGB channel)", valid: (0.0, 1.0e4), domain: (0.0, 4.0) },
    ParamSpec { name: "sigma_ma", symbol: "σ_m,a", meaning: "medulla absorption (per radius)", valid: (0.0, 1.0e4), domain: (0.0, 2.0) },
    ParamSpec { name: "sigma_ms", symbol: "σ_m,s", meaning: "medulla scattering (per radius)", valid: (0.0, 1.0e4), domain: (0.0, 10.0) },
    ParamSpec { name: "g", symbol: "g", meaning: "Henyey–Greenstein anisotropy of the medulla", valid: (0.0, 0.99), domain: (0.0, 0.95) },
    ParamSpec { name: "layers", symbol: "l", meaning: "cuticle layers (continuous)", valid: (0.01, 20.0), domain: (0.2, 2.0) },
];

/// Smallest accepted roughness (rad). Below it the far-field azimuthal quadrature (see
/// `fur.rs`) would need more nodes than it is allowed.
pub const MIN_ROUGHNESS: f64 = 0.02;

/// Why a parameter set was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    #[error("fiber parameter `{name}` is {value}, which is not a finite number")]
    NotFinite { name: &'static str, value: f64 },
    #[error("fiber parameter `{name}` = {value} is outside its valid range [{min}, {max}] ({meaning})")]
    OutOfRange { name: &'static str, value: f64, min: f64, max: f64, meaning: &'static str },
    #[error("unknown fiber preset `{0}`; known presets: {known}", known = PRESET_NAMES.join(", "))]
    UnknownPreset(String),
}

/// Single-fiber parameters of the fur BCSDF (docs/model.md §1), validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiberParams {
    pub kappa: f64,
    pub eta: f64,
    pub alpha: f64,
    pub beta_m: f64,
    pub beta_n: f64,
    /// Cortex absorption per RGB channel.
    pub sigma_ca: Rgb,
    pub sigma_ma: f64,
    pub sigma_ms: f64,
    pub g: f64,
    pub layers: f64,
}

fn check(spec: &ParamSpec, value: f64) -> Result<(), ParamError> {
    if !value.is_finite() {
        return Err(ParamError::NotFinite { name: spec.name, value });
    }
    let (min, max) = spec.valid;
    if value < min || value > max {
        return Err(ParamError::OutOfRange { name: spec.name, value, min, max, meaning: spec.meaning });
    }
    Ok(())
}

impl FiberParams {
    /// Builds a parameter set, refusing NaN/Inf and anything outside the valid ranges of
    /// [`PARAM_SPECS`].
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        kappa: f64,
        eta: f64,
        alpha: f64,
        beta_m: f64,
        beta_n: f64,
        sigma_ca: Rgb,
        sigma_ma: f64,
        sigma_ms: f64,
        g: f64,
        layers: f64,
    ) -> Result<Self, ParamError> {
        let p = Self { kappa, eta, alpha, beta_m, beta_n, sigma_ca, sigma_ma, sigma_ms, g, layers };
        p.validate()?;
        Ok(p)
    }

    /// Checks every field against its valid range (useful after editing fields directly).
    pub fn validate(&self) -> Result<(), ParamError> {
        let s = &PARAM_SPECS;
        check(&s[0], self.kappa)?;
        check(&s[1], self.eta)?;
        check(&s[2], self.alpha)?;
        check(&s[3], self.beta_m)?;
        check(&s[4], self.beta_n)?;
        for c in self.sigma_ca.0 {
            check(&s[5], c)?;
        }
        check(&s[6], self.sigma_ma)?;
        check(&s[7], self.sigma_ms)?;
        check(&s[8], self.g)?;
        check(&s[9], self.layers)?;
        Ok(())
    }

    /// The ten parameters as the network sees them, for one colour channel of σ_c,a.
    pub fn to_array(&self, channel: usize) -> [f64; FIBER_PARAM_COUNT] {
        [
            self.kappa,
            self.eta,
            self.alpha,
            self.beta_m,
            self.beta_n,
            self.sigma_ca.0[channel],
            self.sigma_ma,
            self.sigma_ms,
            self.g,
            self.layers,
        ]
    }

    /// Inverse of [`Self::to_array`] with a grey cortex (σ_c,a equal in all channels), validated.
    pub fn from_array(a: [f64; FIBER_PARAM_COUNT]) -> Result<Self, ParamError> {
        Self::new(a[0], a[1], a[2], a[3], a[4], Rgb::splat(a[5]), a[6], a[7], a[8], a[9])
    }

    /// Whether every parameter lies inside the training domain.
    pub fn in_domain(&self) -> bool {
        (0..3).all(|c| {
            self.to_array(c)
                .iter()
                .zip(PARAM_SPECS.iter())
                .all(|(&v, s)| v >= s.domain.0 && v <= s.domain.1)
        })
    }

    /// A named preset; see [`PRESET_NAMES`].
    pub fn preset(name: &str) -> Result<Self, ParamError> {
        PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, p)| *p)
            .ok_or_else(|| ParamError::UnknownPreset(name.to_string()))
    }

    /// A copy with all absorption removed: the lossless fiber of the furnace tests.
    pub fn lossless(mut self) -> Self {
        self.sigma_ca = Rgb::ZERO;
        self.sigma_ma = 0.0;
        self
    }

    /// Whether the medulla can scatter at all (κ > 0 and σ_m,s > 0): when false the
    /// scattered lobes are skipped entirely.
    pub fn has_medulla(&self) -> bool {
        self.kappa > 0.0 && self.sigma_ms > 0.0
    }
}

const fn deg(d: f64) -> f64 {
    d * std::f64::consts::PI / 180.0
}

// Spectral ratios (R/G, 1, B/G) of the two melanins' absorption (d'Eon et al. 2011 / pbrt), used to
// turn a published scalar σ_c,a (taken as the green channel) into a colour.
const PHEOMELANIN: [f64; 3] = [0.187 / 0.4, 1.0, 1.05 / 0.4];
const EUMELANIN: [f64; 3] = [0.419 / 0.697, 1.0, 1.37 / 0.697];

const fn tint(s: f64, ratio: [f64; 3]) -> Rgb {
    Rgb([s * ratio[0], s * ratio[1], s * ratio[2]])
}

/// Names accepted by [`FiberParams::preset`].
pub const PRESET_NAMES: [&str; 5] = ["red-fox", "example-b", "dark", "light", "lossless"];

/// Named presets. `red-fox` and `example-b` are the two third-party example sets of docs/model.md §1.1
/// (angles converted from degrees; the scalar σ_c,a is the green channel, tinted with pheomelanin and
/// eumelanin ratios respectively). `dark` and `light` are our own; `lossless` is `red-fox` without
/// absorption, for furnace tests.
pub const PRESETS: [(&str, FiberParams); 5] = [
    (
        "red-fox",
        FiberParams {
            kappa: 0.86,
            eta: 1.49,
            alpha: deg(2.64),
            beta_m: deg(9.45),
            beta_n: deg(17.63),
            sigma_ca: tint(0.39, PHEOMELANIN),
            sigma_ma: 0.21,
            sigma_ms: 3.15,
            g: 0.79,
            layers: 0.68,
        },
    ),
    (
        "example-b",
        FiberParams {
            kappa: 0.88,
            eta: 1.55,
            alpha: deg(5.48),
            beta_m: deg(11.64),
            beta_n: deg(7.49),
            sigma_ca: tint(0.64, EUMELANIN),
            sigma_ma: 0.17,
            sigma_ms: 1.69,
            g: 0.44,
            layers: 0.47,
        },
    ),
    (
        "dark",
        FiberParams {
            kappa: 0.5,
            eta: 1.55,
            alpha: deg(3.0),
            beta_m: deg(8.0),
            beta_n: deg(15.0),
            sigma_ca: tint(2.0, EUMELANIN),
            sigma_ma: 0.5,
            sigma_ms: 2.0,
            g: 0.6,
            layers: 1.0,
        },
    ),
    (
        "light",
        FiberParams {
            kappa: 0.7,
            eta: 1.5,
            alpha: deg(2.0),
            beta_m: deg(10.0),
            beta_n: deg(20.0),
            sigma_ca: tint(0.05, PHEOMELANIN),
            sigma_ma: 0.02,
            sigma_ms: 5.0,
            g: 0.8,
            layers: 1.0,
        },
    ),
    (
        "lossless",
        FiberParams {
            kappa: 0.86,
            eta: 1.49,
            alpha: deg(2.64),
            beta_m: deg(9.45),
            beta_n: deg(17.63),
            sigma_ca: Rgb::ZERO,
            sigma_ma: 0.0,
            sigma_ms: 3.15,
            g: 0.79,
            layers: 0.68,
        },
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_inside_the_domain() {
        for (name, p) in PRESETS {
            p.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(p.in_domain(), "{name} outside the training domain");
        }
    }

    #[test]
    fn domain_is_inside_valid_range() {
        for s in PARAM_SPECS {
            assert!(s.valid.0 <= s.domain.0 && s.domain.1 <= s.valid.1 && s.domain.0 < s.domain.1, "{}", s.name);
        }
    }

    #[test]
    fn errors_name_the_parameter() {
        let p = FiberParams::preset("red-fox").unwrap();
        let e = FiberParams { eta: 1.0, ..p }.validate().unwrap_err();
        assert_eq!(
            e.to_string(),
            "fiber parameter `eta` = 1 is outside its valid range [1.0001, 3] (refractive index of cortex and medulla)"
        );
        let e = FiberParams { kappa: 1.0, ..p }.validate().unwrap_err();
        assert!(e.to_string().starts_with("fiber parameter `kappa` = 1 is outside"), "{e}");
        let e = FiberParams { sigma_ca: Rgb::new(0.1, -0.2, 0.1), ..p }.validate().unwrap_err();
        assert!(e.to_string().starts_with("fiber parameter `sigma_ca` = -0.2 is outside"), "{e}");
        let e = FiberParams { beta_n: 0.001, ..p }.validate().unwrap_err();
        assert!(e.to_string().starts_with("fiber parameter `beta_n` = 0.001"), "{e}");
        let e = FiberParams { g: f64::NAN, ..p }.validate().unwrap_err();
        assert_eq!(e.to_string(), "fiber parameter `g` is NaN, which is not a finite number");
        let e = FiberParams::preset("wolf").unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown fiber preset `wolf`; known presets: red-fox, example-b, dark, light, lossless"
        );
    }

    #[test]
    fn array_round_trip() {
        let p = FiberParams::preset("example-b").unwrap();
        let a = p.to_array(1);
        let q = FiberParams::from_array(a).unwrap();
        assert_eq!(q.to_array(1), a);
    }
}
