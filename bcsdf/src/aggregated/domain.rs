//! The network's input domain and input scales: where each of the 13 inputs may lie
//! ([`input_domain`]), the scale the network sees it on ([`INPUT_SCALE`], [`normalise_inputs`]),
//! how tests and checks draw inputs ([`sample_input`]) and which outputs are valid
//! ([`target_rule`], [`check_outputs`]). The contract shared by the simulator's fitter, the trainer,
//! the dataset shards ([`crate::shard`]) and the inference kernel.

use super::{INPUT_COUNT, N_DOMAIN, OUTPUT_COUNT, RHO_DOMAIN, THETA_I_DOMAIN};
use crate::params::PARAM_SPECS;
use crate::sampling::Rng;

/// The inclusive domain of each network input, in [`INPUT_NAMES`](super::INPUT_NAMES) order: the
/// ten fiber parameters' training domains, then ρ, N and θ_i.
pub const fn input_domain() -> [(f64, f64); INPUT_COUNT] {
    let mut d = [(0.0, 0.0); INPUT_COUNT];
    let mut i = 0;
    while i < PARAM_SPECS.len() {
        d[i] = PARAM_SPECS[i].domain;
        i += 1;
    }
    d[10] = RHO_DOMAIN;
    d[11] = N_DOMAIN;
    d[12] = THETA_I_DOMAIN;
    d
}

/// The scale on which the network sees one input: the value and its domain bounds are mapped by
/// [`InputScale::apply`] first, then affinely onto [−1, 1] ([`normalise_inputs`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputScale {
    /// `x` itself.
    Linear,
    /// `ln x` (domain minimum must be > 0).
    Log,
    /// `x^(1/3)` (domain minimum must be ≥ 0). For the absorption coefficients: a many-bounce
    /// bundle's albedo changes most within the first percent of the absorption range, which a
    /// linear scale squeezes into a sliver of [−1, 1]; the cube root spreads it (σ = σ_max·10⁻²
    /// sits at 21 % of the range instead of 1 %) while, unlike a log, keeping σ = 0 finite.
    CubeRoot,
}

impl InputScale {
    /// All scales, in the order of their [`code`](Self::code).
    pub const ALL: [InputScale; 3] = [InputScale::Linear, InputScale::Log, InputScale::CubeRoot];

    /// The value stored in a weights file's `norm.input_scale` tensor.
    pub fn code(self) -> f32 {
        match self {
            InputScale::Linear => 0.0,
            InputScale::Log => 1.0,
            InputScale::CubeRoot => 2.0,
        }
    }

    /// The scale of a stored code; `None` for anything but exactly 0, 1 or 2.
    pub fn from_code(c: f32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.code() == c)
    }

    /// Lower-case name (`linear`, `log`, `cube_root`), as written in model metadata.
    pub fn name(self) -> &'static str {
        match self {
            InputScale::Linear => "linear",
            InputScale::Log => "log",
            InputScale::CubeRoot => "cube_root",
        }
    }

    /// The scaled coordinate of a value inside the domain.
    pub fn apply(self, v: f64) -> f64 {
        match self {
            InputScale::Linear => v,
            InputScale::Log => v.ln(),
            InputScale::CubeRoot => v.cbrt(),
        }
    }

    /// Inverse of [`apply`](Self::apply).
    pub fn invert(self, s: f64) -> f64 {
        match self {
            InputScale::Linear => s,
            InputScale::Log => s.exp(),
            InputScale::CubeRoot => s * s * s,
        }
    }
}

/// The scale of each network input, in [`INPUT_NAMES`](super::INPUT_NAMES) order: cube root for the
/// cortex and medulla absorption σ_c,a, σ_m,a and the medulla scattering σ_m,s, log for the fibre
/// count N, linear for the rest. σ_m,s is included because it was measured to help: without it a lossless fibre's
/// per-hit energy at N = 512 still fell to 0.90 (trainer/README.md, default model).
pub const INPUT_SCALE: [InputScale; INPUT_COUNT] = {
    use InputScale::*;
    [Linear, Linear, Linear, Linear, Linear, CubeRoot, CubeRoot, CubeRoot, Linear, Linear, Linear, Log, Linear]
};

/// The validity rule of each output, as a predicate and a description for error messages.
pub fn target_rule(k: usize) -> (fn(f64) -> bool, &'static str) {
    match k {
        0 => (|v| v > 0.0 && v < 1.0, "u must lie in (0, 1)"),
        1..=3 => (
            |v| (-std::f64::consts::FRAC_PI_2..=std::f64::consts::FRAC_PI_2).contains(&v),
            "lobe centres must lie in [-pi/2, pi/2]",
        ),
        4..=6 => (|v| v > 0.0, "lobe widths must be > 0"),
        _ => (|v| v >= 0.0, "energies and spline values must be >= 0"),
    }
}

/// Checks a decoded output vector against the rules of [`target_rule`]; returns the first violation.
pub fn check_outputs(o: &[f64; OUTPUT_COUNT]) -> Result<(), (usize, &'static str)> {
    for (k, &v) in o.iter().enumerate() {
        let (ok, rule) = target_rule(k);
        if !v.is_finite() || !ok(v) {
            return Err((k, rule));
        }
    }
    Ok(())
}

/// Inputs mapped to [−1, 1] over the domain, each on its [`INPUT_SCALE`]; values outside the
/// domain are clamped first. This is the f64 reference of the kernel's normalisation.
pub fn normalise_inputs(x: &[f64; INPUT_COUNT]) -> [f64; INPUT_COUNT] {
    normalise_inputs_with(x, &INPUT_SCALE)
}

/// [`normalise_inputs`] with given scales (e.g. those a weights file records, which may differ from
/// this build's [`INPUT_SCALE`]).
pub fn normalise_inputs_with(x: &[f64; INPUT_COUNT], scale: &[InputScale; INPUT_COUNT]) -> [f64; INPUT_COUNT] {
    let d = input_domain();
    let mut z = [0.0; INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        let (lo, hi) = d[k];
        let s = scale[k];
        let (v, lo, hi) = (s.apply(x[k].clamp(lo, hi)), s.apply(lo), s.apply(hi));
        z[k] = 2.0 * (v - lo) / (hi - lo) - 1.0;
    }
    z
}

/// Draws one input vector uniformly in each input's scaled coordinate ([`INPUT_SCALE`]): N
/// log-uniformly, σ_c,a, σ_m,a and σ_m,s as σ_max·u³, the rest uniformly. Uniform in the space the network
/// sees, so tests and the parity check cover the low-absorption end as densely as the rest.
pub fn sample_input(rng: &mut Rng) -> [f64; INPUT_COUNT] {
    let d = input_domain();
    let mut x = [0.0; INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        let (lo, hi) = d[k];
        let s = INPUT_SCALE[k];
        let u = rng.uniform();
        let (slo, shi) = (s.apply(lo), s.apply(hi));
        x[k] = s.invert(slo + u * (shi - slo)).clamp(lo, hi);
    }
    x
}

/// [`sample_input`] with both absorption coefficients (σ_c,a, σ_m,a) set to 0: a lossless fiber
/// anywhere else in the domain, whose bundle must return every photon.
pub fn sample_lossless_input(rng: &mut Rng) -> [f64; INPUT_COUNT] {
    let mut x = sample_input(rng);
    for (k, spec) in PARAM_SPECS.iter().enumerate() {
        if spec.name == "sigma_ca" || spec.name == "sigma_ma" {
            x[k] = 0.0;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregated::INPUT_NAMES;

    #[test]
    fn input_scales_map_the_domain_onto_the_unit_interval() {
        let d = input_domain();
        let lo = normalise_inputs(&d.map(|p| p.0));
        let hi = normalise_inputs(&d.map(|p| p.1));
        for k in 0..INPUT_COUNT {
            assert!((lo[k] + 1.0).abs() < 1e-12 && (hi[k] - 1.0).abs() < 1e-12, "{}: {} {}", INPUT_NAMES[k], lo[k], hi[k]);
        }
        // The absorption inputs' first percent gets a fifth of the range (cube root), not 1 %.
        let mut x = d.map(|p| p.0);
        for k in [5, 6] {
            assert_eq!(INPUT_SCALE[k], InputScale::CubeRoot);
            x[k] = 0.01 * d[k].1;
        }
        let z = normalise_inputs(&x);
        for k in [5, 6] {
            assert!((z[k] - (2.0 * 0.01f64.cbrt() - 1.0)).abs() < 1e-12, "{}: {}", INPUT_NAMES[k], z[k]);
        }
        for s in InputScale::ALL {
            assert_eq!(InputScale::from_code(s.code()), Some(s));
            for v in [0.5, 1.0, 3.7] {
                assert!((s.invert(s.apply(v)) - v).abs() < 1e-12, "{s:?} {v}");
            }
        }
        assert_eq!(InputScale::from_code(3.0), None);
        assert_eq!(InputScale::from_code(0.5), None);
        assert_eq!(InputScale::from_code(f32::NAN), None);
        // Sampling is uniform in the scaled coordinate: about 21.5 % of the draws of σ_c,a fall
        // below σ_max/100 (cbrt 0.01), and every draw stays inside the domain.
        let mut rng = Rng::new(5);
        let n = 20_000;
        let mut below = 0;
        for _ in 0..n {
            let x = sample_input(&mut rng);
            for k in 0..INPUT_COUNT {
                assert!(x[k] >= d[k].0 && x[k] <= d[k].1, "{}: {}", INPUT_NAMES[k], x[k]);
            }
            below += usize::from(x[5] < 0.01 * d[5].1);
        }
        let frac = below as f64 / n as f64;
        assert!((frac - 0.01f64.cbrt()).abs() < 0.02, "fraction below 1 % of σ_max: {frac}");
    }
}
