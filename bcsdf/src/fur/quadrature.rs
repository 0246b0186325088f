//! The far-field average over the offset h by quadrature: the model's definition (docs/model.md §1).
//!
//! The far field averages the near-field lobes over the offset h at which light meets the fiber,
//! with a fixed Gauss–Legendre quadrature in γ = asin h that is *part of the model* (n nodes from
//! β_n, clamped to [16, 160]). Each node splits its energy into R, TT, TRT, TT^s, TRT^s and a
//! residual lobe for the higher orders; the derivation and why the quadrature is in γ are in
//! `docs/single-fiber-model.md`.
//!
//! This is the exact but slow form (every eval sums n nodes). The renderer and the simulator use
//! the tabulated form ([`super::QuadratureFrame`]), whose azimuthal tables are built from this one; this
//! frame stays as the reference the tables are measured against.
//!
//! Invariant: eval, pdf and sample use the same nodes, so sampling is exact (`sample` picks a node
//! by its weight, a lobe by the node's channel-mean energy, then θ and φ from that lobe, and `pdf`
//! is the same mixture written out), and for a lossless fiber every node's energies sum to 1
//! (with the guided light returned, [`super::GuidedLight`]), so every sample weight `eval/pdf` is
//! exactly 1.

use crate::azimuthal::{sample_wrapped_gaussian, wrapped_gaussian};
use crate::fresnel::{cuticle_reflectance, projected_index};
use crate::longitudinal::r_cone_sin;
use super::longitudinal_terms::{LongitudinalShape, LongitudinalTerms, marschner_centres};
use crate::math::{PI, TAU, safe_asin, safe_sqrt, wrap_angle};
use crate::medulla::MedullaProfiles;
use crate::sampling::choose;
use super::directions::{self, Conditioning, LobeSum};
use super::escape::{EscapeFactor, ExitAngle, GuidedLight};
use super::first_exit::{TurnedCorners, TurnedProfiles};
use super::facets;
use super::scattered_latitudes::ScatteredLatitudes;
use super::{LOBE_COUNT, LobeBreakdown};
use crate::{BcsdfSample, FiberParams, Lobe, Rgb, Vec3};

const MIN_NODES: usize = 48;
const MAX_NODES: usize = 480;
/// Walls followed one by one after TRT's before the rest is summed as a series (tilted paths are
/// trapped or not within a few reflections; untilted the series is exact from the first).
const LATER_WALLS: usize = 24;

/// The quadrature form of the fur BCSDF for one parameter set.
#[derive(Clone, Debug)]
pub struct Quadrature {
    params: FiberParams,
    profiles: &'static MedullaProfiles,
    /// (h, weight) per quadrature node.
    nodes: Vec<(f64, f64)>,
    shape: LongitudinalShape,
    /// Share of the medulla's scattered light that leaves the fiber ([`super::escape`]).
    escape: EscapeFactor,
    /// The first walk's exit azimuths turned by the boundary ([`super::first_exit`]; None without
    /// a medulla).
    turned: Option<TurnedProfiles>,
    guided: GuidedLight,
}

/// Per-direction projected quantities (docs/model.md §1.2: σ' = σ / cos θ_t).
#[derive(Clone, Copy, Debug)]
struct Projection {
    sin_o: f64,
    cos_o: f64,
    eta_p: f64,
    sigma_ca: Rgb,
    sigma_ma: f64,
    sigma_ms: f64,
    slice: crate::medulla::SigmaG,
    /// θ_t's position among the escape factor's entry angles.
    exit_at: ExitAngle,
}

/// Per-node data for one conditioning direction.
#[derive(Clone, Copy, Debug)]
pub(super) struct Node {
    /// Quadrature weight (for eval).
    pub(super) quad: f64,
    /// Selection weight (for sampling and pdf): the quadrature weight, or zero if nothing scatters
    /// at this node.
    pub(super) weight: f64,
    /// Lobe energies per channel.
    pub(super) energy: [Rgb; LOBE_COUNT],
    /// Lobe selection probabilities (channel-mean energies, normalised).
    pub(super) select: [f64; LOBE_COUNT],
    /// Azimuthal centres of R, TT, TRT.
    pub(super) centre: [f64; 3],
    /// How far (in sine) the latitude R leaves at lies from the model's R cone at the azimuth it
    /// leaves at ([`LongitudinalTerms::m_r`]).
    pub(super) r_offset: f64,
    /// Shifts from the fiber's relative azimuth to the medulla profile's azimuth for TT^s, TRT^s.
    pub(super) shift: [f64; 2],
    /// The first walk's azimuthal lookup (None without a medulla or when the chord misses it).
    pub(super) cn: Option<TurnedCorners>,
    pub(super) mirrored: bool,
}

/// What [`Quadrature::node`] computes for one offset.
#[derive(Clone, Copy, Debug)]
struct NodeTerms {
    energy: [Rgb; LOBE_COUNT],
    /// Azimuthal centres of R, TT, TRT: where the node's paths leave.
    centre: [f64; 3],
    gamma_i: f64,
    gamma_t: f64,
    /// The first walk's azimuthal lookup and whether the node is the mirrored one.
    cn: Option<(TurnedCorners, bool)>,
    /// Per channel, the share of the node's scattered light that scattered again before it got
    /// out.
    rescattered: Rgb,
    /// Sines of the latitudes at which R, TT and TRT leave.
    exit_sin: [f64; 3],
}

/// The quadrature form prepared for one conditioning direction `wo`: the per-node energies and
/// lobe geometry are computed once; `eval`, `pdf` and `sample` then sum over the nodes.
#[derive(Clone, Debug)]
pub struct QuadratureFrame<'a> {
    bcsdf: &'a Quadrature,
    wo: Conditioning,
    pub(super) nodes: Vec<Node>,
    long: LongitudinalTerms,
    pub(super) energy: [Rgb; LOBE_COUNT],
    /// Sum of node weights (the normalisation of node selection).
    pub(super) node_total: f64,
    pub(super) rescattered: Rescattered,
    /// The scattered lobes' latitudes (None without a medulla).
    pub(super) scattered: Option<ScatteredLatitudes>,
    /// How far (in sine) the TT and TRT cone centres lie from Marschner's shifts
    /// ([`LongitudinalTerms::new`]).
    pub(super) latitude_offsets: [f64; 2],
}

/// The two parts of the scattered lobes (TT^s, TRT^s). The light that gets out at the end of its
/// first walk keeps the medulla profile's azimuth and the first walk's latitudes; the share that
/// was reflected back into the medulla and scattered again (B of [`super::escape`]) is spread
/// uniformly in φ, at latitudes of its own ([`ScatteredLatitudes::later`]). Generations after the
/// first enter the medulla turned by the outer boundary's reflections, by π − 2 asin of their
/// impact parameter each, which spans most of the circle at the presets' κ, and walk again: the
/// physical fiber's re-scattered light is within 0.006–0.016 of uniform in φ for the weakly
/// absorbing presets (docs/single-fiber-model.md, "The exit followed exactly").
#[derive(Clone, Copy, Debug)]
pub(super) struct Rescattered {
    /// Per channel, the share of the scattered lobes' energy that scattered again.
    pub(super) share: Rgb,
    /// That share in the density sampling draws from (the channel mean).
    pub(super) pick: f64,
}

impl Rescattered {
    fn new(share: Rgb) -> Self {
        Self { share, pick: share.mean() }
    }

    /// A scattered lobe's term per channel and its sampling density, from that of the first
    /// walk's light and that of the light that scattered again (each a density over the sphere).
    pub(super) fn mix(&self, first: f64, later: f64) -> (Rgb, f64) {
        (Rgb(std::array::from_fn(|c| first + self.share.0[c] * (later - first))), first + self.pick * (later - first))
    }
}

/// Gauss–Legendre nodes in γ are spaced at most ≈ π²/(2n) apart (in the middle); the azimuthal
/// centres move by 2Δγ, and that step must stay under 1.5 β_n for the sum of per-node Gaussians to
/// be smooth: n ≥ π²/(1.5 β_n). Three times that, and at least 48: the tilted facets put steep
/// features into the integrand (total internal reflection setting in at an inner facet, R's exit
/// azimuth jumping where the tilted reflection turns tangent), which fewer fixed nodes alias into
/// lobes that wobble with θ_o between the table rows. Per-lobe rel-L2 of the tables against the
/// quadrature at |θ_o| ≤ 60°: up to 1.8 % (TRT) with the old count, 5.1 % (example-b's R) with
/// twice it, 0.76 % with three times; building a table costs about the node count times the rows
/// (docs/single-fiber-model.md, "Tabulation").
fn node_count(beta_n: f64) -> usize {
    // Even, so that every node has a mirror: a node at h = 0 would read the medulla's azimuthal
    // profile at offset 0, which the walks leave a few 10⁻³ from symmetric in φ.
    ((PI * PI / (0.5 * beta_n)).ceil() as usize).clamp(MIN_NODES, MAX_NODES).div_ceil(2) * 2
}


impl Quadrature {
    /// The model for `params` with profile tables `profiles` (built by [`super::FurBcsdf`]).
    pub(super) fn with_profiles(params: FiberParams, profiles: &'static MedullaProfiles) -> Self {
        Self::with_guided_light(params, profiles, GuidedLight::Returned)
    }

    /// The same, with a choice of where an absorption-free fiber's guided light goes.
    pub(super) fn with_guided_light(params: FiberParams, profiles: &'static MedullaProfiles, guided: GuidedLight) -> Self {
        let n = node_count(params.beta_n);
        let raw: Vec<(f64, f64)> = crate::math::gauss_legendre(n)
            .into_iter()
            .map(|(x, w)| {
                let gamma = 0.5 * PI * x;
                (gamma.sin(), w * gamma.cos())
            })
            .collect();
        // Exact ±h symmetry (Newton leaves the two halves a few ulps apart; `prepare` mirrors).
        let raw: Vec<(f64, f64)> = (0..n)
            .map(|k| if k < n.div_ceil(2) { raw[k] } else { (-raw[n - 1 - k].0, raw[n - 1 - k].1) })
            .map(|(h, w)| (if h.abs() < 1e-15 { 0.0 } else { h }, w))
            .collect();
        let total: f64 = raw.iter().map(|r| r.1).sum();
        let nodes = raw.into_iter().map(|(h, w)| (h, w / total)).collect();
        let escape = EscapeFactor::new(&params, profiles, guided);
        let turned = params.has_medulla().then(|| TurnedProfiles::new(&params, profiles, escape.angles()));
        Self { params, profiles, nodes, shape: LongitudinalShape::new(&params), escape, turned, guided }
    }

    pub fn params(&self) -> &FiberParams {
        &self.params
    }

    /// Where an absorption-free fiber's guided light goes in this model.
    pub fn guided_light(&self) -> GuidedLight {
        self.guided
    }

    pub(super) fn profiles(&self) -> &'static MedullaProfiles {
        self.profiles
    }

    /// The first walk's turned azimuthal profiles (None without a medulla).
    pub(super) fn turned(&self) -> Option<&TurnedProfiles> {
        self.turned.as_ref()
    }

    /// The longitudinal lobes at θ_o with the TT and TRT centres moved by `offsets`, shared with
    /// the tabulated frame.
    pub(super) fn longitudinal_terms(&self, sin_o: f64, cos_o: f64, offsets: [f64; 2]) -> LongitudinalTerms {
        LongitudinalTerms::new(&self.shape, sin_o, cos_o, offsets)
    }

    /// The scattered lobes' latitudes at θ_o (None without a medulla). The medulla tables were
    /// walked from inside the fiber, so their entry angle is the refracted θ_t = asin(sin θ_o / η),
    /// not θ_o (docs/single-fiber-model.md, departure 3b: shape error 0.222 → 0.087 at 60°).
    pub(super) fn scattered_latitudes(&self, sin_o: f64) -> Option<ScatteredLatitudes> {
        let p = &self.params;
        p.has_medulla().then(|| {
            let theta_t = (sin_o / p.eta).clamp(-1.0, 1.0).asin();
            ScatteredLatitudes::new(self.profiles, &self.escape, self.optical_radius(sin_o), p.g, theta_t, p.eta, p.alpha)
        })
    }


    /// Number of offset quadrature nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The medulla's projected optical radius κ·σ′_m,s at θ_o (what its tables are looked up by).
    pub(super) fn optical_radius(&self, sin_o: f64) -> f64 {
        let sin_t = sin_o / self.params.eta;
        self.params.sigma_ms / safe_sqrt(1.0 - sin_t * sin_t) * self.params.kappa
    }

    /// Quantities that depend on the conditioning direction only.
    fn projection(&self, sin_o: f64, cos_o: f64) -> Projection {
        let p = &self.params;
        let eta = p.eta;
        let eta_p = projected_index(eta, sin_o, cos_o);
        let sin_t = sin_o / eta;
        let cos_t = safe_sqrt(1.0 - sin_t * sin_t);
        let theta_t = sin_t.clamp(-1.0, 1.0).asin();
        let sigma_ms = p.sigma_ms / cos_t;
        Projection {
            sin_o,
            cos_o,
            eta_p,
            sigma_ca: p.sigma_ca / cos_t,
            sigma_ma: p.sigma_ma / cos_t,
            sigma_ms,
            slice: self.profiles.slice(self.optical_radius(sin_o), p.g),
            exit_at: self.escape.exit_angle(theta_t),
        }
    }

    /// Lobe energies at one offset `h` for conditioning direction `wo` (the integrand of the
    /// far-field average). Defined for every h ∈ [−1, 1], the ends included.
    pub fn energies_at(&self, wo: Vec3, h: f64) -> [Rgb; LOBE_COUNT] {
        let Conditioning { sin_o, cos_o, .. } = Conditioning::of(wo);
        self.node(&self.projection(sin_o, cos_o), h).energy
    }

    /// Energies, azimuthal geometry and medulla lookup of one offset.
    fn node(&self, pr: &Projection, h: f64) -> NodeTerms {
        let p = &self.params;
        let h = h.clamp(-1.0, 1.0);
        let gamma_i = safe_asin(h);
        let hp = h / pr.eta_p;
        let gamma_t = safe_asin(hp);
        let f = cuticle_reflectance(pr.cos_o * gamma_i.cos(), p.eta, p.layers);
        let d2 = if hp.abs() < p.kappa { safe_sqrt(p.kappa * p.kappa - hp * hp) } else { 0.0 };
        let d1 = (gamma_t.cos() - d2).max(0.0);
        let sigma_em = pr.sigma_ma + pr.sigma_ms;
        let t_pass = (pr.sigma_ca * (-2.0 * d1) - Rgb::splat(2.0 * d2 * sigma_em)).exp();
        let (q, cn, rescattered) = if let (Some(turned), true) = (&self.turned, d2 > 0.0) {
            let prof = self.profiles;
            let hm = (hp / p.kappa).clamp(-1.0, 1.0);
            let p_scatter = pr.sigma_ms / sigma_em * -(-2.0 * d2 * sigma_em).exp_m1();
            // The walks' paths are 3D lengths (their walk is 3D), so they take the unprojected
            // σ_m,a; σ′ here counted the obliquity twice (docs/single-fiber-model.md, "Checked
            // against a physical fiber": TT^s −7.6 % / −12 % at 60° / 80° before, +0.2 % / −0.5 % after).
            // The walks' mean of e^{−σ L} given their first flight's absorption (which p_scatter
            // already holds: the table since version 4), not e^{−σ · mean L}; the way out, cortex
            // and boundary with every internal reflection, is the escape factor.
            let medulla = prof.transmission_in(&pr.slice, hm.abs(), p.sigma_ma * p.kappa);
            let att = (pr.sigma_ca * -d1).exp() * medulla;
            // What gets out depends on where the first walk starts: walks entering near the
            // medulla's rim leave near it, where the boundary traps the most
            // (docs/single-fiber-model.md, "The escape by entry offset, the walks' absorption and
            // the tilted boundary"); and, the boundary being tilted, on the sign of θ_t.
            let [escape, later] = self.escape.at_offset(pr.exit_at, hm.abs(), pr.sin_o < 0.0);
            let rescattered = Rgb(std::array::from_fn(|c| if escape.0[c] > 0.0 { (later.0[c] / escape.0[c]).clamp(0.0, 1.0) } else { 0.0 }));
            (att * escape * p_scatter, Some((turned.corners(pr.exit_at, hm.abs()), hm < 0.0)), rescattered)
        } else {
            (Rgb::ZERO, None, Rgb::ZERO)
        };
        // The first three interfaces at their tilted facets ([`facets`]); the higher orders go on
        // wall by wall through theirs. Any reflectances leave a lossless node's energies summing to
        // 1 (with q = 1 − T, each wall lets out what it does not send round again) but for what
        // stays inside for good, which the guided-light choice returns or loses.
        let path = facets::follow(p, pr.sin_o, pr.cos_o, h);
        let [f1, f2, f3] = path.reflectance;
        let a3 = t_pass * t_pass * ((1.0 - f1) * f2 * f3);
        let residual = self.residual(a3, t_pass, q, f, facets::later_walls(p, path.after_trt));
        let energy = [
            Rgb::splat(f1),
            t_pass * ((1.0 - f1) * (1.0 - f2)),
            t_pass * t_pass * ((1.0 - f1) * f2 * (1.0 - f3)),
            q * (1.0 - f1),
            t_pass * q * ((1.0 - f1) * f2),
            residual,
        ];
        // The exact exit azimuths, unwrapped next to the Bravais centres so that a node's centres
        // move continuously with h. A path that leaves along the axis has no azimuth: it arrived
        // along it (θ = ±π/2 exactly, reflected at the untilted normal), where the exact azimuths
        // tend to the Bravais ones.
        let bravais = [-2.0 * gamma_i, 2.0 * gamma_t - 2.0 * gamma_i + PI, 4.0 * gamma_t - 2.0 * gamma_i + TAU];
        let centre = std::array::from_fn(|j| path.exit_azimuth[j].map_or(bravais[j], |a| bravais[j] + wrap_angle(a - bravais[j])));
        NodeTerms { energy, centre, gamma_i, gamma_t, cn, rescattered, exit_sin: path.exit_sin }
    }

    /// The orders after TRT: `inside` is what the third wall sent back in, per channel. At each
    /// further wall (1 − f_k) leaves after a pass (T), or the medulla's q on the way, and f_k·T
    /// goes round again; the walls' f_k come from the tilted path ([`facets::later_walls`]).
    /// Untilted every f_k is the node's f and this is the geometric series a₃ (q + (1 − f) T) /
    /// (1 − f T) of the untilted model. Tilted, light the third wall reflects totally is driven
    /// steeper and meets only walls that reflect it totally too: in a clear `red-fox` fiber at
    /// 60° the physical fiber lets none of it out (it is absorbed along the fiber) where the series
    /// let out 2.6 % of the incident light (docs/single-fiber-model.md, "The higher orders'
    /// path"). After [`LATER_WALLS`] walls the rest is summed as the series at the last wall's f.
    /// What stays inside for good (f·T = 1: nothing absorbs it, nothing scatters it out) is light
    /// guided along the fiber: let out or lost as [`GuidedLight`] says.
    fn residual(&self, mut inside: Rgb, t_pass: Rgb, q: Rgb, f: f64, mut walls: impl Iterator<Item = f64>) -> Rgb {
        let p = &self.params;
        let mut out = Rgb::ZERO;
        let mut last = f;
        for _ in 0..LATER_WALLS {
            if !(inside.max_channel() > 1e-12) {
                break;
            }
            last = walls.next().unwrap_or(last);
            out = out + inside * (t_pass * (1.0 - last) + q);
            inside = inside * t_pass * last;
        }
        Rgb(std::array::from_fn(|c| {
            let (t, rest) = (t_pass.0[c], inside.0[c]);
            let den = 1.0 - last * t;
            let tail = if den > 0.0 {
                (rest * ((1.0 - last) * t + q.0[c]) / den).min(rest)
            } else if self.guided.lets_out(p, c) {
                rest
            } else {
                0.0
            };
            out.0[c] + tail
        }))
    }

    /// Prepares the model for conditioning direction `wo` (unit, local frame).
    pub fn prepare(&self, wo: Vec3) -> QuadratureFrame<'_> {
        let wo = Conditioning::of(wo);
        let (sin_o, cos_o) = (wo.sin_o, wo.cos_o);
        let pr = self.projection(sin_o, cos_o);
        let mut nodes = Vec::with_capacity(self.nodes.len());
        let mut energy = [Rgb::ZERO; LOBE_COUNT];
        let mut node_total = 0.0;
        // The scattered lobes' energy that scattered again, summed over the nodes.
        let mut later = Rgb::ZERO;
        let alpha = self.params.alpha.sin_cos();
        // TT's and TRT's energies and their energy-weighted exit sines, summed over the nodes.
        let mut exits = [[0.0f64; 2]; 2];
        let n = self.nodes.len();
        let mut cache: Vec<NodeTerms> = Vec::with_capacity(n / 2 + 1);
        for (k, &(h, w)) in self.nodes.iter().enumerate() {
            // Nodes come in ±h pairs with equal energies and mirrored geometry (the tilt is along
            // the axis, which the mirror z → −z keeps): compute the first half, mirror the second
            // (which also makes the model exactly symmetric in φ).
            let NodeTerms { energy: e, centre, gamma_i, gamma_t, cn, rescattered, exit_sin } = if k < n.div_ceil(2) {
                let v = self.node(&pr, h);
                cache.push(v);
                v
            } else {
                let v = cache[n - 1 - k];
                NodeTerms { centre: v.centre.map(|c| -c), gamma_i: -v.gamma_i, gamma_t: -v.gamma_t, cn: v.cn.map(|(c, m)| (c, !m)), ..v }
            };
            let means = e.map(Rgb::mean);
            let total: f64 = means.iter().sum();
            let weight = if total > 0.0 && total.is_finite() { w } else { 0.0 };
            let select = if weight > 0.0 { means.map(|m| m / total) } else { [0.0; LOBE_COUNT] };
            for (acc, ei) in energy.iter_mut().zip(e.iter()) {
                *acc += *ei * w;
            }
            later += (e[3] + e[4]) * rescattered * w;
            for (acc, (m, s)) in exits.iter_mut().zip(means[1..3].iter().zip(&exit_sin[1..])) {
                *acc = [acc[0] + w * m, acc[1] + w * m * s];
            }
            node_total += weight;
            let dg = gamma_t - gamma_i;
            nodes.push(Node {
                quad: w,
                weight,
                energy: e,
                select,
                centre,
                r_offset: exit_sin[0] - r_cone_sin(sin_o, cos_o, alpha, (0.5 * centre[0]).cos()),
                shift: [dg, dg + PI + 2.0 * gamma_t],
                cn: cn.map(|c| c.0),
                mirrored: cn.is_some_and(|c| c.1),
            });
        }
        // Where no TT (TRT) light gets out, its lobe carries no energy and keeps Marschner's centre.
        let marschner = marschner_centres(&self.shape, sin_o, cos_o);
        let latitude_offsets = std::array::from_fn(|j| {
            let [e, es] = exits[j];
            if e > 0.0 && es.is_finite() { es / e - marschner[j] } else { 0.0 }
        });
        QuadratureFrame {
            bcsdf: self,
            wo,
            nodes,
            long: self.longitudinal_terms(sin_o, cos_o, latitude_offsets),
            latitude_offsets,
            energy,
            node_total,
            rescattered: Rescattered::new(Rgb(std::array::from_fn(|c| {
                let total = energy[3].0[c] + energy[4].0[c];
                if total > 0.0 && total.is_finite() { (later.0[c] / total).clamp(0.0, 1.0) } else { 0.0 }
            }))),
            scattered: self.scattered_latitudes(sin_o),
        }
    }
}

impl QuadratureFrame<'_> {
    /// Directional albedo (sum of the lobe energies).
    pub fn albedo(&self) -> Rgb {
        self.energy.iter().fold(Rgb::ZERO, |a, &b| a + b)
    }

    /// `S · cos θ_i` per lobe and the energies.
    pub fn lobes(&self, wi: Vec3) -> LobeBreakdown {
        directions::lobes(self, wi)
    }

    /// `S(wi, wo) · cos θ_i` and the sampling density of `wi`, in one pass.
    pub fn eval_pdf(&self, wi: Vec3) -> (Rgb, f64) {
        directions::eval_pdf(self, wi)
    }

    pub fn eval(&self, wi: Vec3) -> Rgb {
        self.eval_pdf(wi).0
    }

    /// Draws a direction from four uniforms (node and lobe; θ; θ; φ) without evaluating it: the
    /// building block of [`Self::sample`], and all a histogram test needs.
    pub fn sample_direction(&self, u: [f64; 4]) -> Option<(Vec3, Lobe)> {
        let p = &self.bcsdf.params;
        let (k, u0) = self.choose_node(u[0])?;
        let node = &self.nodes[k];
        let (j, _, _) = choose(&node.select, u0)?;
        let lobe = Lobe::ALL[j];
        let phi = match lobe {
            Lobe::R | Lobe::TT | Lobe::TRT => {
                let width = p.beta_n * ((j + 1) as f64).sqrt();
                wrap_angle(node.centre[j] + sample_wrapped_gaussian(u[3], width))
            }
            Lobe::TTs | Lobe::TRTs => {
                let (cn, lat, turned) = (node.cn.as_ref()?, self.scattered.as_ref()?, self.bcsdf.turned.as_ref()?);
                let w = self.rescattered.pick;
                let (phi, sin_i) = if u[3] < w {
                    // Scattered again: uniform in φ, at its own latitudes.
                    (wrap_angle(-PI + TAU * (u[3] / w)), lat.sample_later(u[1]))
                } else {
                    let u3 = ((u[3] - w) / (1.0 - w)).clamp(0.0, crate::sampling::ONE_MINUS_EPSILON);
                    let phi = wrap_angle(turned.sample(cn, u3, node.mirrored) + node.shift[j - 3]);
                    (phi, lat.sample_first(u[1], phi))
                };
                let cos_i = safe_sqrt(1.0 - sin_i * sin_i);
                return Some((self.wo.direction(sin_i, cos_i, phi), lobe));
            }
            Lobe::Residual => wrap_angle(-PI + TAU * u[3]),
        };
        let sin_i = match lobe {
            Lobe::R => self.long.m_r(phi, [node.r_offset, 0.0]).sample(u[1], u[2]),
            _ => self.long.sample(lobe, phi, u[1], u[2], [0.0; 2])?,
        };
        let cos_i = safe_sqrt(1.0 - sin_i * sin_i);
        Some((self.wo.direction(sin_i, cos_i, phi), lobe))
    }

    /// Node chosen in proportion to its selection weight, with the remapped uniform.
    fn choose_node(&self, u: f64) -> Option<(usize, f64)> {
        if !(self.node_total > 0.0) {
            return None;
        }
        let target = u * self.node_total;
        let mut acc = 0.0;
        let mut last = None;
        for (k, n) in self.nodes.iter().enumerate() {
            if n.weight <= 0.0 {
                continue;
            }
            last = Some(k);
            if target < acc + n.weight {
                return Some((k, ((target - acc) / n.weight).clamp(0.0, crate::sampling::ONE_MINUS_EPSILON)));
            }
            acc += n.weight;
        }
        last.map(|k| (k, crate::sampling::ONE_MINUS_EPSILON))
    }

    /// Draws `wi` from four uniforms and evaluates it; `pdf` equals [`Self::pdf`] at `wi`.
    pub fn sample(&self, u: [f64; 4]) -> Option<BcsdfSample> {
        let (wi, lobe) = self.sample_direction(u)?;
        let (value, pdf) = self.eval_pdf(wi);
        if !(pdf > 0.0) || !pdf.is_finite() || !value.is_finite() {
            return None;
        }
        Some(BcsdfSample { wi, value, pdf, lobe })
    }

}

impl LobeSum for QuadratureFrame<'_> {
    fn conditioning(&self) -> &Conditioning {
        &self.wo
    }

    fn energies(&self) -> [Rgb; LOBE_COUNT] {
        self.energy
    }

    fn evaluate(&self, sin_i: f64, cos_i: f64, phi: f64) -> ([Rgb; LOBE_COUNT], f64) {
        let p = &self.bcsdf.params;
        let m = self.long.eval(sin_i, cos_i, phi, [0.0; 2]);
        let (m_first, m_later) = self.scattered.as_ref().map_or((0.0, 0.0), |l| l.both(sin_i, phi));
        let widths = [p.beta_n, p.beta_n * std::f64::consts::SQRT_2, p.beta_n * 3f64.sqrt()];
        let mut value = [Rgb::ZERO; LOBE_COUNT];
        let mut pdf = 0.0;
        for node in &self.nodes {
            let mut lobe = [0.0; LOBE_COUNT];
            // The scattered lobes' azimuthal terms differ per channel (their uniform share does).
            let mut scattered = [Rgb::ZERO; 2];
            // R at the latitude this node's reflection leaves at: its cone's centre follows the
            // node's offset, which the tilt moves away from the one its azimuth would give.
            lobe[0] = self.long.m_r(phi, [node.r_offset, 0.0]).eval(sin_i, cos_i) * wrapped_gaussian(phi - node.centre[0], widths[0]);
            for j in 1..3 {
                lobe[j] = m[j] * wrapped_gaussian(phi - node.centre[j], widths[j]);
            }
            if let (Some(cn), Some(turned)) = (&node.cn, &self.bcsdf.turned) {
                for s in 0..2 {
                    let first = m_first * turned.pdf(cn, phi - node.shift[s], node.mirrored);
                    let (value, density) = self.rescattered.mix(first, m_later / TAU);
                    scattered[s] = value;
                    lobe[3 + s] = density;
                }
            }
            lobe[5] = m[5] / TAU;
            let select = if self.node_total > 0.0 { node.weight / self.node_total } else { 0.0 };
            for j in 0..LOBE_COUNT {
                value[j] += match j {
                    3 | 4 => node.energy[j] * scattered[j - 3] * node.quad,
                    _ => node.energy[j] * (node.quad * lobe[j]),
                };
                pdf += select * node.select[j] * lobe[j];
            }
        }
        (value, pdf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PRESET_NAMES;

    #[test]
    fn untilted_every_lobe_leaves_on_its_cone_and_the_tilt_bends_tt_by_its_prism() {
        let profiles = MedullaProfiles::embedded();
        for name in PRESET_NAMES {
            let p = FiberParams { alpha: 0.0, ..FiberParams::preset(name).unwrap() };
            let q = Quadrature::with_profiles(p, profiles);
            for theta in [-PI / 2.0, -1.0f64, 0.0, 0.5, 1.2, PI / 2.0] {
                let f = q.prepare(Vec3::new(theta.sin(), theta.cos().max(0.0), 0.0));
                assert!(f.latitude_offsets.iter().all(|x| x.abs() < 1e-12), "{name} θ {theta}: {:?}", f.latitude_offsets);
                assert!(f.nodes.iter().all(|n| n.r_offset.abs() < 1e-12), "{name} θ {theta}: R leaves off its cone");
            }
        }
        // Tilted, light from −60°: example-b's TT leaves at 45.7° (its facets' prism), not at
        // Marschner's −θ_o − α = 54.5°, and the tables put the lobe's peak there too.
        let p = FiberParams::preset("example-b").unwrap();
        let fur = crate::FurBcsdf::new(p);
        let (s, c) = (-PI / 3.0).sin_cos();
        let wo = Vec3::new(s, c, 0.0);
        let f = fur.quadrature().prepare(wo);
        let tt = (marschner_centres(&LongitudinalShape::new(&p), s, c)[0] + f.latitude_offsets[0]).asin().to_degrees();
        assert!((tt - 45.7).abs() < 0.1, "TT's centre {tt}°");
        // The tables' TT lobe at φ = π has the vMF's mean latitude for that centre: E[sin θ] =
        // sin θ_c (coth(1/v) − v), v = β_m².
        let frame = fur.prepare(wo);
        let (mut m0, mut m1) = (0.0, 0.0);
        for k in 0..1800 {
            let t = ((k as f64 + 0.5) * 0.05).to_radians();
            let w = frame.lobes(frame.direction(t.sin(), t.cos(), PI)).value[1].mean() * t.cos();
            (m0, m1) = (m0 + w, m1 + w * t.sin());
        }
        let v = p.beta_m * p.beta_m;
        let centre = (m1 / m0 / (1.0 / (1.0 / v).tanh() - v)).asin().to_degrees();
        assert!((centre - 45.7).abs() < 0.3, "the tables' TT lobe is centred at {centre}°");
        // R's offsets stay small where the reflection follows the tilted facet.
        assert!(f.nodes.iter().all(|n| n.r_offset.abs() < 0.05), "R's offsets");
    }
}
