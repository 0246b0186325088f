//! The aggregated-fiber BCSDF (docs/model.md §3, Zhu et al. 2022 §4.1): the single fiber's lobes
//! scaled by u, the extended lobes t, m, b, and direct transport d, with exact importance
//! sampling; its 15 parameters ([`AggregatedOutputs`]) are the data layout that the simulator's
//! fitter, the trainer and the inference kernel share. [`domain`] holds the network inputs'
//! domain, the scales the network sees them on and the validity rules of the outputs.
//!
//! Invariant: [`AggregatedFrame::new`] repairs any outputs (values into their ranges, energies
//! scaled so the total is ≤ 1) and counts what it changed, so the BCSDF never gains energy.

pub mod domain;

use crate::params::{FiberParams, FIBER_PARAM_COUNT, PARAM_SPECS};

/// Network inputs: the ten fiber parameters, then ρ, N, θ_i.
pub const INPUT_COUNT: usize = FIBER_PARAM_COUNT + 3;
/// Network outputs: u, θ_t, θ_m, θ_b, β_t, β_m', β_b, A_t, A_m, A_b, y0..y4.
pub const OUTPUT_COUNT: usize = 15;

/// Input names in network order.
pub const INPUT_NAMES: [&str; INPUT_COUNT] = [
    PARAM_SPECS[0].name,
    PARAM_SPECS[1].name,
    PARAM_SPECS[2].name,
    PARAM_SPECS[3].name,
    PARAM_SPECS[4].name,
    PARAM_SPECS[5].name,
    PARAM_SPECS[6].name,
    PARAM_SPECS[7].name,
    PARAM_SPECS[8].name,
    PARAM_SPECS[9].name,
    "rho",
    "n_fibers",
    "theta_i",
];

/// Output names in network order.
pub const OUTPUT_NAMES: [&str; OUTPUT_COUNT] = [
    "u", "theta_t", "theta_m", "theta_b", "beta_t", "beta_m_ext", "beta_b", "a_t", "a_m", "a_b", "y0", "y1",
    "y2", "y3", "y4",
];

/// Bundle-statistics domain of the network inputs beyond the fiber parameters.
pub const RHO_DOMAIN: (f64, f64) = (0.05, 0.6);
/// Number of fibers per aggregate; the network sees it on a log scale.
pub const N_DOMAIN: (f64, f64) = (1.0, 1000.0);
/// Incident longitudinal angle.
pub const THETA_I_DOMAIN: (f64, f64) = (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);

/// The 15 numbers that extend the single-fiber model to an aggregate, in network order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AggregatedOutputs {
    /// Scale of the inherited single-fiber lobes, in (0, 1).
    pub u: f64,
    /// Centres of the top, middle and bottom longitudinal lobes (rad).
    pub theta_t: f64,
    pub theta_m: f64,
    pub theta_b: f64,
    /// Their widths (rad, stdev.).
    pub beta_t: f64,
    pub beta_m: f64,
    pub beta_b: f64,
    /// Their energies.
    pub a_t: f64,
    pub a_m: f64,
    pub a_b: f64,
    /// Azimuthal spline control values at φ = −π, −3π/4, −π/2, −π/4, 0 (mirrored to (0, π)).
    pub y: [f64; 5],
}

impl AggregatedOutputs {
    /// Per-hit energy of these outputs before the repair rule: u·E_single + A_t + A_m + A_b + A_d,
    /// for the single fiber's albedo `single` and the direct transmission `a_d` (1 for a bundle
    /// that absorbs nothing).
    pub fn hit_energy(&self, single: f64, a_d: f64) -> f64 {
        self.u * single + self.a_t + self.a_m + self.a_b + a_d
    }

    pub fn to_array(&self) -> [f64; OUTPUT_COUNT] {
        let y = self.y;
        [
            self.u, self.theta_t, self.theta_m, self.theta_b, self.beta_t, self.beta_m, self.beta_b, self.a_t,
            self.a_m, self.a_b, y[0], y[1], y[2], y[3], y[4],
        ]
    }
    pub fn from_array(a: [f64; OUTPUT_COUNT]) -> Self {
        Self {
            u: a[0],
            theta_t: a[1],
            theta_m: a[2],
            theta_b: a[3],
            beta_t: a[4],
            beta_m: a[5],
            beta_b: a[6],
            a_t: a[7],
            a_m: a[8],
            a_b: a[9],
            y: [a[10], a[11], a[12], a[13], a[14]],
        }
    }
}

/// Everything the aggregated BCSDF needs: the member fibers, the bundle statistics, the fitted or
/// predicted outputs (one set per colour channel, since σ_c,a differs per channel) and the direct
/// transmission A_d.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AggregatedParams {
    pub fiber: FiberParams,
    /// Density ρ = N r² / R².
    pub rho: f64,
    /// Number of fibers N.
    pub n_fibers: f64,
    pub outputs: [AggregatedOutputs; 3],
    pub a_d: f64,
}

use crate::azimuthal::{sample_wrapped_gaussian, wrapped_gaussian};
use crate::fur::{FurBcsdf, FurFrame};
use crate::longitudinal::{LobeWidth, Longitudinal};
use std::sync::LazyLock;
use crate::math::{FRAC_PI_2, PI, Rgb, Vec3, safe_sqrt, sin_latitude, wrap_angle};
use crate::params::MIN_ROUGHNESS;
use crate::sampling::choose;
use crate::spline::AzimuthalSpline;
use crate::{Bcsdf, BcsdfSample, Lobe};

/// Width (rad) of the direct-transport lobe in θ and φ (docs/model.md §3.3).
pub const BETA_DIRECT: f64 = 0.05;
/// Largest accepted extended-lobe width; wider lobes are repaired down to it.
pub const MAX_EXTENDED_BETA: f64 = 1.5;

/// Components of the aggregated BCSDF, for breakdowns and sampling statistics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AggregatedLobe {
    /// u × a single-fiber lobe.
    Inherited(Lobe),
    Top,
    Middle,
    Bottom,
    Direct,
}

/// What the repair rule changed in one set of outputs (see [`repair`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Repairs {
    /// Non-finite numbers replaced.
    pub non_finite: u32,
    /// Values moved into their valid ranges.
    pub clamped: u32,
    /// Energies scaled down so the total stays ≤ 1.
    pub energy_scaled: u32,
}

impl Repairs {
    pub fn any(&self) -> bool {
        self.non_finite + self.clamped + self.energy_scaled > 0
    }
    fn add(&mut self, o: Repairs) {
        self.non_finite += o.non_finite;
        self.clamped += o.clamped;
        self.energy_scaled += o.energy_scaled;
    }
}

/// The repair rule that makes any 15 numbers a valid, energy-conserving aggregated model for one
/// channel, given the single fiber's albedo `e_single` and the direct transmission `a_d`:
///
/// 1. a non-finite value becomes its neutral default (u = 0, θ_t = π/2, θ_m = 0, θ_b = −π/2,
///    β = 0.3, A = 0, y = 1);
/// 2. u is clamped to [0, 1], angles to [−π/2, π/2], widths to [MIN_ROUGHNESS, 1.5], energies and
///    spline values to ≥ 0; all-zero spline values become all ones;
/// 3. if u·E + A_t + A_m + A_b + A_d > 1, the extended energies are scaled to fit the remaining
///    budget 1 − A_d − u·E; if even u·E + A_d > 1, they become 0 and u is lowered to fit.
pub fn repair(o: &AggregatedOutputs, e_single: f64, a_d: f64) -> (AggregatedOutputs, Repairs) {
    let mut r = Repairs::default();
    let mut fix = |v: f64, default: f64, lo: f64, hi: f64| -> f64 {
        if !v.is_finite() {
            r.non_finite += 1;
            return default;
        }
        if v < lo || v > hi {
            r.clamped += 1;
            return v.clamp(lo, hi);
        }
        v
    };
    let inf = f64::INFINITY;
    let mut out = AggregatedOutputs {
        u: fix(o.u, 0.0, 0.0, 1.0),
        theta_t: fix(o.theta_t, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2),
        theta_m: fix(o.theta_m, 0.0, -FRAC_PI_2, FRAC_PI_2),
        theta_b: fix(o.theta_b, -FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2),
        beta_t: fix(o.beta_t, 0.3, MIN_ROUGHNESS, MAX_EXTENDED_BETA),
        beta_m: fix(o.beta_m, 0.3, MIN_ROUGHNESS, MAX_EXTENDED_BETA),
        beta_b: fix(o.beta_b, 0.3, MIN_ROUGHNESS, MAX_EXTENDED_BETA),
        a_t: fix(o.a_t, 0.0, 0.0, inf),
        a_m: fix(o.a_m, 0.0, 0.0, inf),
        a_b: fix(o.a_b, 0.0, 0.0, inf),
        y: o.y.map(|v| fix(v, 1.0, 0.0, inf)),
    };
    if out.y.iter().sum::<f64>() <= 0.0 || !out.y.iter().sum::<f64>().is_finite() {
        r.clamped += 1;
        out.y = [1.0; 5];
    }
    let a_d = a_d.clamp(0.0, 1.0);
    let e_single = e_single.clamp(0.0, 1.0);
    let ext = out.a_t + out.a_m + out.a_b;
    let budget = 1.0 - a_d - out.u * e_single;
    if budget < 0.0 {
        r.energy_scaled += 1;
        out.a_t = 0.0;
        out.a_m = 0.0;
        out.a_b = 0.0;
        out.u = if e_single > 0.0 { ((1.0 - a_d) / e_single).clamp(0.0, 1.0) } else { 0.0 };
    } else if ext > budget {
        r.energy_scaled += 1;
        let s = budget / ext;
        out.a_t *= s;
        out.a_m *= s;
        out.a_b *= s;
    }
    (out, r)
}

/// Removes the direct component from normalised selection weights and normalises the rest.
fn drop_direct(select: &mut [f64; 11]) {
    select[10] = 0.0;
    let total: f64 = select.iter().sum();
    if total > 0.0 {
        select.iter_mut().for_each(|s| *s /= total);
    }
}

/// The direct lobe's width, prepared once (it is a constant).
static DIRECT_WIDTH: LazyLock<LobeWidth> = LazyLock::new(|| LobeWidth::new(BETA_DIRECT));

/// One channel's extended lobes, ready to evaluate.
#[derive(Clone, Copy, Debug)]
struct Extended {
    m: [Longitudinal; 3],
    a: [f64; 3],
    spline: AzimuthalSpline,
}

impl Extended {
    /// A channel without energy, overwritten as the frame is built.
    const UNUSED: Extended = Extended { m: [Longitudinal::FLAT; 3], a: [0.0; 3], spline: AzimuthalSpline::UNIFORM };
}

/// The aggregated-fiber BCSDF of a bundle: the member fiber's model plus the bundle statistics.
/// Its 15 outputs depend on θ of the conditioning direction, so they are passed to [`Self::prepare`]
/// (from the network, a fit, or a table).
#[derive(Clone, Debug)]
pub struct AggregatedBcsdf {
    fiber: FurBcsdf,
    rho: f64,
    n_fibers: f64,
    a_d: f64,
}

/// The aggregated BCSDF prepared for one conditioning direction and its outputs.
#[derive(Clone, Debug)]
pub struct AggregatedFrame<'a> {
    /// The member fiber's frame: its energies, its lobes for the inherited part, and the
    /// conditioning direction's angles, which every component reads relative azimuths from.
    fur: FurFrame<'a>,
    u: Rgb,
    ext: [Extended; 3],
    direct: Longitudinal,
    a_d: f64,
    /// Component selection weights: inherited, then (lobe x, channel c) as 3·x + c, then direct.
    select: [f64; 11],
    repairs: Repairs,
}

impl AggregatedBcsdf {
    /// `a_d` is the direct transmission (e.g. from `simulator direct`'s fit); it is clamped to [0, 1].
    pub fn new(fiber: FurBcsdf, rho: f64, n_fibers: f64, a_d: f64) -> Self {
        Self { fiber, rho, n_fibers, a_d: if a_d.is_finite() { a_d.clamp(0.0, 1.0) } else { 0.0 } }
    }
    pub fn fiber(&self) -> &FurBcsdf {
        &self.fiber
    }
    pub fn rho(&self) -> f64 {
        self.rho
    }
    pub fn n_fibers(&self) -> f64 {
        self.n_fibers
    }
    pub fn a_d(&self) -> f64 {
        self.a_d
    }

    /// Prepares for conditioning direction `wo` with one set of outputs per colour channel;
    /// out-of-range outputs are repaired (see [`repair`]) and counted in the frame.
    pub fn prepare(&self, wo: Vec3, outputs: &[AggregatedOutputs; 3]) -> AggregatedFrame<'_> {
        AggregatedFrame::new(&self.fiber, self.a_d, wo, outputs)
    }
}

impl<'a> AggregatedFrame<'a> {
    /// The frame of an aggregate of `fiber`s with direct transmission `a_d` (clamped to [0, 1]),
    /// borrowing the member model: a renderer whose A_d varies per segment shades every hit from
    /// one shared `FurBcsdf` without building an [`AggregatedBcsdf`] per hit.
    /// Components below [`SKIP_ENERGY`] are dropped (see there).
    pub fn new(fiber: &'a FurBcsdf, a_d: f64, wo: Vec3, outputs: &[AggregatedOutputs; 3]) -> Self {
        Self::with_threshold(fiber, a_d, wo, outputs, SKIP_ENERGY)
    }

    /// [`Self::new`] with a chosen energy threshold: a component (the inherited part, or one
    /// extended lobe in one channel) whose energy is below `threshold` in every channel it has is
    /// neither evaluated nor sampled. 0 keeps everything (the exact model).
    pub fn with_threshold(fiber: &'a FurBcsdf, a_d: f64, wo: Vec3, outputs: &[AggregatedOutputs; 3], threshold: f64) -> Self {
        Self::build(fiber, a_d, wo, outputs, threshold, true)
    }

    /// `new(..).without_direct()` built in place: what a renderer that decides the direct part as
    /// null collisions shades with (the same values bit for bit, without moving the 1.4 kB frame
    /// twice).
    pub fn scattering(fiber: &'a FurBcsdf, a_d: f64, wo: Vec3, outputs: &[AggregatedOutputs; 3]) -> Self {
        Self::build(fiber, a_d, wo, outputs, SKIP_ENERGY, false)
    }

    fn build(fiber: &'a FurBcsdf, a_d: f64, wo: Vec3, outputs: &[AggregatedOutputs; 3], threshold: f64, direct: bool) -> Self {
        let a_d = if a_d.is_finite() { a_d.clamp(0.0, 1.0) } else { 0.0 };
        // Built in place, field by field: assembled from locals, with `array::from_fn` over the
        // 232-byte channels, the frame took 13 copies on the way out (a fifth of its time).
        let fur = fiber.prepare(wo);
        let sin_o = fur.theta_o().0;
        let mut frame = AggregatedFrame {
            fur,
            u: Rgb::ZERO,
            ext: [Extended::UNUSED; 3],
            direct: Longitudinal::with_width(-sin_o, *DIRECT_WIDTH),
            a_d: if direct { a_d } else { 0.0 },
            select: [0.0; 11],
            repairs: Repairs::default(),
        };
        let e_single = frame.fur.albedo();
        for c in 0..3 {
            let (o, r) = repair(&outputs[c], e_single.0[c], a_d);
            frame.repairs.add(r);
            frame.u.0[c] = o.u;
            // A lobe below the threshold is neither evaluated nor sampled, so its shape (a sine
            // and, for a wide lobe, an exponential) is not built either.
            let a = [o.a_t, o.a_m, o.a_b].map(|a| if a < threshold { 0.0 } else { a });
            let lobe = |a: f64, theta: f64, beta: f64| if a > 0.0 { Longitudinal::new(sin_latitude(theta), beta) } else { Longitudinal::FLAT };
            let e = &mut frame.ext[c];
            e.m = [lobe(a[0], o.theta_t, o.beta_t), lobe(a[1], o.theta_m, o.beta_m), lobe(a[2], o.theta_b, o.beta_b)];
            e.a = a;
            e.spline = AzimuthalSpline::new(o.y);
        }
        // Skip what carries (almost) no energy: dense bundles fit u ≈ 0, and the inherited part is
        // the costly one (a full single-fiber evaluation per direction).
        if (0..3).all(|c| frame.u.0[c] * e_single.0[c] < threshold) {
            frame.u = Rgb::ZERO;
        }
        let select = &mut frame.select;
        select[0] = (frame.u * e_single).mean();
        for x in 0..3 {
            for c in 0..3 {
                select[1 + 3 * x + c] = frame.ext[c].a[x] / 3.0;
            }
        }
        select[10] = a_d;
        let total: f64 = select.iter().sum();
        if total > 0.0 {
            select.iter_mut().for_each(|s| *s /= total);
        }
        if !direct {
            // Exactly the steps of `without_direct`.
            drop_direct(select);
        }
        frame
    }
}

impl AggregatedFrame<'_> {
    /// The frame without its direct-transport component: what a renderer scatters with after it
    /// has let a fraction A_d of the hits pass straight through as null collisions (A_d's lobe is
    /// a 0.05 rad blur of the straight-through direction; treated as exact). The other components
    /// keep the outputs repaired against the real A_d; their sum is the albedo minus A_d.
    pub fn without_direct(mut self) -> Self {
        self.a_d = 0.0;
        drop_direct(&mut self.select);
        self
    }

    /// What the repair rule changed in this frame's outputs.
    pub fn repairs(&self) -> Repairs {
        self.repairs
    }

    /// Energy per channel: u·E_single + A_t + A_m + A_b + A_d (never above 1).
    pub fn albedo(&self) -> Rgb {
        let mut e = self.u * self.fur.albedo() + Rgb::splat(self.a_d);
        for c in 0..3 {
            e.0[c] += self.ext[c].a.iter().sum::<f64>();
        }
        e
    }

    /// Per-component energies: inherited (u·E_single), top, middle, bottom, direct.
    pub fn energies(&self) -> [Rgb; 5] {
        let a = |x: usize| Rgb(std::array::from_fn(|c| self.ext[c].a[x]));
        [self.u * self.fur.albedo(), a(0), a(1), a(2), Rgb::splat(self.a_d)]
    }

    /// Per-component values (inherited, top, middle, bottom, direct) and the pdf.
    /// The direction's angles are found once, by the fiber frame, for every component.
    fn evaluate(&self, wi: Vec3) -> ([Rgb; 5], f64) {
        let Some((s, c, phi)) = self.fur.relative(wi) else { return ([Rgb::ZERO; 5], 0.0) };
        let mut v = [Rgb::ZERO; 5];
        let mut pdf = 0.0;
        if self.select[0] > 0.0 {
            let (fv, fpdf) = self.fur.eval_pdf_at(s, c, phi);
            v[0] = self.u * fv;
            pdf = self.select[0] * fpdf;
        }
        for ch in 0..3 {
            let e = &self.ext[ch];
            if e.a.iter().all(|&a| a == 0.0) {
                continue;
            }
            let n = e.spline.eval(phi);
            for x in 0..3 {
                // A lobe below the threshold adds nothing (and is never sampled).
                if e.a[x] == 0.0 {
                    continue;
                }
                let shape = e.m[x].eval(s, c) * n;
                v[1 + x].0[ch] = e.a[x] * shape;
                pdf += self.select[1 + 3 * x + ch] * shape;
            }
        }
        // A scattering frame (the renderer's) has no direct part: its lobe is not evaluated.
        if self.a_d > 0.0 {
            let d = self.direct.eval(s, c) * wrapped_gaussian(phi - PI, BETA_DIRECT);
            v[4] = Rgb::splat(self.a_d * d);
            pdf += self.select[10] * d;
        }
        (v, pdf)
    }

    /// Per-component values of `eval` (inherited, top, middle, bottom, direct).
    pub fn components(&self, wi: Vec3) -> [Rgb; 5] {
        self.evaluate(wi).0
    }

    pub fn eval_pdf(&self, wi: Vec3) -> (Rgb, f64) {
        let (v, pdf) = self.evaluate(wi);
        (v.iter().fold(Rgb::ZERO, |a, &b| a + b), pdf)
    }

    pub fn eval(&self, wi: Vec3) -> Rgb {
        self.eval_pdf(wi).0
    }

    pub fn pdf(&self, wi: Vec3) -> f64 {
        self.eval_pdf(wi).1
    }

    /// Draws a direction: a component with its selection weight, then that component's shape.
    pub fn sample_direction(&self, u: [f64; 4]) -> Option<(Vec3, AggregatedLobe)> {
        let (k, u0, _) = choose(&self.select, u[0])?;
        let dir = |sin_i: f64, phi: f64| self.fur.direction(sin_i, safe_sqrt(1.0 - sin_i * sin_i), phi);
        match k {
            0 => self.fur.sample_direction([u0, u[1], u[2], u[3]]).map(|(w, l)| (w, AggregatedLobe::Inherited(l))),
            10 => {
                let phi = PI + sample_wrapped_gaussian(u[3], BETA_DIRECT);
                Some((dir(self.direct.sample(u[1], u[2]), wrap_angle(phi)), AggregatedLobe::Direct))
            }
            _ => {
                let (x, ch) = ((k - 1) / 3, (k - 1) % 3);
                let e = &self.ext[ch];
                let lobe = [AggregatedLobe::Top, AggregatedLobe::Middle, AggregatedLobe::Bottom][x];
                Some((dir(e.m[x].sample(u[1], u[2]), e.spline.sample(u[3])), lobe))
            }
        }
    }

    /// Draws `wi` from four uniforms and evaluates it as [`Self::eval_pdf`] does (one set of
    /// angles for every component): `value` and `pdf` are those of `wi` exactly. Evaluated at the
    /// drawn angles instead (with the fiber's fallback at the poles), 248 of 2·10⁵ `stress` cases
    /// missed: tiny values next to a table node of 0 entirely, and weights well above the floor by
    /// up to 9·10⁻⁹ relative.
    pub fn sample(&self, u: [f64; 4]) -> Option<BcsdfSample> {
        let (wi, lobe) = self.sample_direction(u)?;
        let (value, pdf) = self.eval_pdf(wi);
        if !(pdf > 0.0) || !pdf.is_finite() || !value.is_finite() {
            return None;
        }
        let lobe = match lobe {
            AggregatedLobe::Inherited(l) => l,
            _ => Lobe::Residual,
        };
        Some(BcsdfSample { wi, value, pdf, lobe })
    }

    /// sin θ of the conditioning direction (the network's θ_i input is its asin).
    pub fn sin_theta_o(&self) -> f64 {
        self.fur.theta_o().0
    }
}

/// An aggregated BCSDF with a function that supplies the outputs for each θ_i (network, fit,
/// table), usable wherever a [`Bcsdf`] is expected.
pub struct AggregatedModel<F> {
    pub bcsdf: AggregatedBcsdf,
    pub outputs: F,
}

impl<F> std::fmt::Debug for AggregatedModel<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AggregatedModel").field("bcsdf", &self.bcsdf).finish_non_exhaustive()
    }
}

impl<F: Fn(f64) -> [AggregatedOutputs; 3] + Send + Sync> AggregatedModel<F> {
    pub fn prepare(&self, wo: Vec3) -> AggregatedFrame<'_> {
        let theta = wo.x.clamp(-1.0, 1.0).asin();
        self.bcsdf.prepare(wo, &(self.outputs)(if theta.is_finite() { theta } else { 0.0 }))
    }
}

impl<F: Fn(f64) -> [AggregatedOutputs; 3] + Send + Sync> Bcsdf for AggregatedModel<F> {
    fn eval(&self, wi: Vec3, wo: Vec3) -> Rgb {
        self.prepare(wo).eval(wi)
    }
    fn pdf(&self, wi: Vec3, wo: Vec3) -> f64 {
        self.prepare(wo).pdf(wi)
    }
    fn sample(&self, wo: Vec3, u: [f64; 4]) -> Option<BcsdfSample> {
        self.prepare(wo).sample(u)
    }
    fn albedo(&self, wo: Vec3) -> Rgb {
        self.prepare(wo).albedo()
    }
}

/// Energy below which a component of the aggregated BCSDF is dropped ([`AggregatedFrame::new`]):
/// 10⁻³ of the incident energy per component and channel. The bias is an energy loss of at most
/// 10⁻³ per component (4·10⁻³ per hit in the worst case); measured on lossless fibers in
/// `tests/tests/furnace.rs`.
pub const SKIP_ENERGY: f64 = 1e-3;

/// Coefficients (a, b, c, d) of A_d = max(0, (a + b·N·ρ)^c + d) fitted by `simulator direct` to
/// bundles with the clumped placement (radial density ∝ 1 − (s/R)², docs/direct-clumped), the
/// placement the training set is simulated with (it matches the cross-section of the renderer's
/// aggregated strands, docs/bundle-simulation.md).
pub const DIRECT_FIT_CLUMPED: [f64; 4] = [1.1811, 6.5900, -0.5730, 0.0137];
/// The same fit for uniform non-overlapping placement (docs/direct).
pub const DIRECT_FIT_UNIFORM: [f64; 4] = [1.2502, 3.8513, -0.7214, 0.0006];

/// Direct transmission A_d(N, ρ) of an aggregate of `n` fibers at density `rho`: the fraction of
/// light that crosses the bundle without hitting a fiber (docs/model.md §2.3: the seed's functional form
/// with our coefficients, [`DIRECT_FIT_CLUMPED`], the training placement). Non-finite inputs give 0.
pub fn direct_transmission(n: f64, rho: f64) -> f64 {
    direct_transmission_fit(&DIRECT_FIT_CLUMPED, n, rho)
}

/// A_d = max(0, (a + b·N·ρ)^c + d) with the given coefficients, at most 1.
pub fn direct_transmission_fit(&[a, b, c, d]: &[f64; 4], n: f64, rho: f64) -> f64 {
    let x = n * rho;
    if !x.is_finite() {
        return 0.0;
    }
    ((a + b * x.max(0.0)).powf(c) + d).clamp(0.0, 1.0)
}

#[cfg(test)]
mod direct_tests {
    use super::{direct_transmission, direct_transmission_fit, DIRECT_FIT_UNIFORM};

    #[test]
    fn direct_transmission_follows_the_fit_and_stays_in_range() {
        // (1.1811 + 6.59·8·0.05)^(−0.573) + 0.0137
        let want = (1.1811f64 + 6.59 * 0.4).powf(-0.573) + 0.0137;
        assert!((direct_transmission(8.0, 0.05) - want).abs() < 1e-15);
        let want = (1.2502f64 + 3.8513 * 0.4).powf(-0.7214) + 0.0006;
        assert!((direct_transmission_fit(&DIRECT_FIT_UNIFORM, 8.0, 0.05) - want).abs() < 1e-15);
        let mut prev = 1.0;
        for k in 0..200 {
            let x = 0.05 * 1.1f64.powi(k);
            let a = direct_transmission(x, 1.0);
            assert!((0.0..=1.0).contains(&a) && a <= prev, "A_d({x}) = {a}");
            prev = a;
        }
        assert_eq!(direct_transmission(f64::NAN, 0.3), 0.0);
        assert_eq!(direct_transmission(f64::INFINITY, 0.3), 0.0);
    }
}
