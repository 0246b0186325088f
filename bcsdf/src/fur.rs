//! The single-fiber far-field fur BCSDF (Yan et al. 2017, "double cylinder"; docs/model.md §1).
//!
//! The model is defined by a quadrature over the offset h ([`quadrature`]): every lobe is a
//! longitudinal term M_j(θ_i | θ_o, φ), which does not depend on h, times an azimuthal term summed
//! over the h nodes. That sum depends only on the material, |θ_o| and φ, so [`FurBcsdf`] tabulates
//! it once per material ([`table`]) and a prepared [`FurFrame`] evaluates a lobe as M_j times a
//! bilinear table lookup: tens of nanoseconds instead of a sum over 22–160 nodes. Sampling draws
//! from the same tables, so sampling stays exact (`pdf == sample.pdf`, and for a lossless fiber
//! every sample weight is 1 up to the tables' f32 rounding). How far the tables are from the
//! quadrature is measured in `docs/single-fiber-model.md`, "Tabulation".

mod accuracy;
mod directions;
mod escape;
mod facets;
mod fingerprint;
mod first_exit;
mod longitudinal_terms;
pub mod quadrature;
mod scattered_latitudes;
mod table;

use crate::math::{TAU, safe_sqrt};
use crate::medulla::MedullaProfiles;
use crate::sampling::choose;
use crate::{Bcsdf, BcsdfSample, FiberParams, Lobe, Rgb, Vec3};
use directions::{Conditioning, LobeSum};
use longitudinal_terms::LongitudinalTerms;
use quadrature::Quadrature;
use std::sync::Arc;
use table::{AzimuthalTable, R_OFFSET, R_SPREAD, Row, TABULATED};

pub use accuracy::{SAME_CODE_TOLERANCE, resample_tolerance, tabulation_error};
pub use escape::GuidedLight;
pub use facets::{radial, reflect_off_facet, refract_through_facet};
pub use fingerprint::model_fingerprint;
pub use table::TableSize;

/// Number of lobes reported by breakdowns, in [`Lobe::ALL`] order.
pub const LOBE_COUNT: usize = 6;

/// Per-lobe values of one direction pair and per-lobe energies of the conditioning direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LobeBreakdown {
    /// Contribution of each lobe to `eval`, in [`Lobe::ALL`] order.
    pub value: [Rgb; LOBE_COUNT],
    /// Energy (directional albedo) of each lobe.
    pub energy: [Rgb; LOBE_COUNT],
}

/// The single-fiber fur BCSDF for one parameter set. Build once per material and reuse: clones
/// share the tables.
#[derive(Clone, Debug)]
pub struct FurBcsdf {
    quadrature: Quadrature,
    table: Arc<AzimuthalTable>,
}

/// The BCSDF prepared for one conditioning direction `wo`: the two table rows around θ_o and the
/// longitudinal lobes. The renderer and the simulator prepare one frame per scattering event.
#[derive(Clone, Debug)]
pub struct FurFrame<'a> {
    bcsdf: &'a FurBcsdf,
    wo: Conditioning,
    rows: [&'a Row; 2],
    /// Interpolation weights of the rows (eval and energies).
    weight: [f64; 2],
    /// Weight of each row's sampling density, normalised by the row's total mass.
    pdf_weight: [f64; 2],
    /// The rows' sampling weights (a row without mass is never chosen).
    pick: [f64; 2],
    long: LongitudinalTerms,
    energy: [Rgb; LOBE_COUNT],
}

/// A direction drawn by [`FurFrame::sample_direction`], with the angles it was built from.
#[derive(Clone, Copy, Debug)]
struct Drawn {
    wi: Vec3,
    sin_i: f64,
    cos_i: f64,
    phi: f64,
    lobe: Lobe,
}

impl FurBcsdf {
    /// The model for `params`, using the embedded medulla profiles.
    pub fn new(params: FiberParams) -> Self {
        Self::with_profiles(params, MedullaProfiles::embedded())
    }

    /// The model with a choice of where an absorption-free fiber's guided light goes:
    /// [`GuidedLight::Lost`] is the far field of an infinitely long fiber (what `simulator fiber`
    /// compares with); [`Self::new`] builds [`GuidedLight::Returned`]. With any absorption the two
    /// are the same model.
    pub fn with_guided_light(params: FiberParams, guided: GuidedLight) -> Self {
        let quadrature = Quadrature::with_guided_light(params, MedullaProfiles::embedded(), guided);
        Self::tabulating(quadrature, TableSize::for_beta_n(params.beta_n))
    }

    /// The model with explicit profile tables (tests, regenerated tables).
    pub fn with_profiles(params: FiberParams, profiles: &'static MedullaProfiles) -> Self {
        Self::with_table_size(params, profiles, TableSize::for_beta_n(params.beta_n))
    }

    /// The model with an explicit table resolution (for measuring the tabulation error).
    ///
    /// # Panics
    /// If the size has fewer than 2 rows or fewer than 8 (or an odd number of) φ points.
    pub fn with_table_size(params: FiberParams, profiles: &'static MedullaProfiles, size: TableSize) -> Self {
        Self::tabulating(Quadrature::with_profiles(params, profiles), size)
    }

    /// The model whose tables, of `size`, `quadrature` fills on first use.
    fn tabulating(quadrature: Quadrature, size: TableSize) -> Self {
        Self { quadrature, table: Arc::new(AzimuthalTable::new(size)) }
    }

    pub fn params(&self) -> &FiberParams {
        self.quadrature.params()
    }

    /// Where an absorption-free fiber's guided light goes in this model.
    pub fn guided_light(&self) -> GuidedLight {
        self.quadrature.guided_light()
    }

    /// Number of offset quadrature nodes the tables integrate.
    pub fn node_count(&self) -> usize {
        self.quadrature.node_count()
    }

    pub fn table_size(&self) -> TableSize {
        self.table.size()
    }

    /// Builds every table row now. Rows are otherwise built on first use; a renderer calls this
    /// while loading so that no render pays for it.
    pub fn tabulate(&self) {
        self.table.build_all(&self.quadrature);
    }

    /// The model's quadrature form: exact and slow, the reference the tables are measured against.
    pub fn quadrature(&self) -> &Quadrature {
        &self.quadrature
    }

    /// Lobe energies at one offset `h` for conditioning direction `wo` (the integrand of the
    /// far-field average). Defined for every h ∈ [−1, 1], the ends included.
    pub fn energies_at(&self, wo: Vec3, h: f64) -> [Rgb; LOBE_COUNT] {
        self.quadrature.energies_at(wo, h)
    }

    /// Prepares the model for conditioning direction `wo` (unit, local frame).
    pub fn prepare(&self, wo: Vec3) -> FurFrame<'_> {
        let wo = Conditioning::of(wo);
        let (sin_o, cos_o) = (wo.sin_o, wo.cos_o);
        let q = &self.quadrature;
        let (r0, r1, t) = self.table.rows_for(sin_o, cos_o);
        let rows = [self.table.row(q, r0), self.table.row(q, r1)];
        let weight = [1.0 - t, t];
        let pick = [0, 1].map(|r| if rows[r].total > 0.0 { weight[r] } else { 0.0 });
        let picked = pick[0] + pick[1];
        let pdf_weight = [0, 1].map(|r| if pick[r] > 0.0 { pick[r] / picked / rows[r].total } else { 0.0 });
        let energy = std::array::from_fn(|j| rows[0].energy[j] * weight[0] + rows[1].energy[j] * weight[1]);
        let offsets = std::array::from_fn(|j| rows[0].latitude_offsets[j] * weight[0] + rows[1].latitude_offsets[j] * weight[1]);
        let long = q.longitudinal_terms(sin_o, cos_o, offsets);
        FurFrame { bcsdf: self, wo, rows, weight, pdf_weight, pick, long, energy }
    }
}

impl FurFrame<'_> {
    /// Energy of each lobe for the conditioning direction.
    pub fn lobe_energies(&self) -> [Rgb; LOBE_COUNT] {
        self.energy
    }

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

    pub fn pdf(&self, wi: Vec3) -> f64 {
        self.eval_pdf(wi).1
    }

    /// Draws a direction from four uniforms (row and lobe; θ; θ; φ) without evaluating it: the
    /// building block of [`Self::sample`], and all a histogram test needs.
    pub fn sample_direction(&self, u: [f64; 4]) -> Option<(Vec3, Lobe)> {
        self.draw(u).map(|d| (d.wi, d.lobe))
    }

    /// (sin θ_i, cos θ_i, relative azimuth) of a finite `wi` in this frame: what the aggregated
    /// frame evaluates its own lobes at, so that a direction's angles are found once per hit.
    pub(crate) fn relative(&self, wi: Vec3) -> Option<(f64, f64, f64)> {
        self.wo.relative(wi)
    }

    /// The direction at (θ_i, relative azimuth φ): the inverse of [`Self::relative`].
    pub(crate) fn direction(&self, sin_i: f64, cos_i: f64, phi: f64) -> Vec3 {
        self.wo.direction(sin_i, cos_i, phi)
    }

    /// [`Self::eval_pdf`] at angles from [`Self::relative`] (or drawn ones).
    pub(crate) fn eval_pdf_at(&self, sin_i: f64, cos_i: f64, phi: f64) -> (Rgb, f64) {
        let (v, pdf) = self.evaluate(sin_i, cos_i, phi);
        (v.iter().fold(Rgb::ZERO, |a, &b| a + b), pdf)
    }

    /// The sampled direction with its angles, which `sample` evaluates without recovering them.
    fn draw(&self, u: [f64; 4]) -> Option<Drawn> {
        let (r, u0, _) = choose(&self.pick, u[0])?;
        let row = self.rows[r];
        let (j, _, _) = choose(&row.mass, u0)?;
        let lobe = Lobe::ALL[j];
        let (sin_i, phi) = match lobe {
            Lobe::TTs | Lobe::TRTs => {
                let lat = row.scattered.as_ref()?;
                // The light that scattered again (uniform in φ, its own latitudes), or the first
                // walk's (the table's φ, the first walk's latitudes), by their masses.
                let later = row.later_mass[j - 3] / row.mass[j];
                if u[3] < later {
                    let phi = -std::f64::consts::PI + TAU * (u[3] / later);
                    (lat.sample_later(u[1]), phi)
                } else {
                    let phi = row.sample_phi(j, ((u[3] - later) / (1.0 - later)).clamp(0.0, crate::sampling::ONE_MINUS_EPSILON));
                    (lat.sample_first(u[1], phi), phi)
                }
            }
            _ => {
                let phi = if j < TABULATED { row.sample_phi(j, u[3]) } else { -std::f64::consts::PI + TAU * u[3] };
                let r_offset = if lobe == Lobe::R { self.r_offset(self.bcsdf.table.phi_cell(phi)) } else { [0.0; 2] };
                (self.long.sample(lobe, phi, u[1], u[2], r_offset)?, phi)
            }
        };
        let cos_i = safe_sqrt(1.0 - sin_i * sin_i);
        Some(Drawn { wi: self.wo.direction(sin_i, cos_i, phi), sin_i, cos_i, phi, lobe })
    }

    /// Draws `wi` from four uniforms and evaluates it; `pdf` equals [`Self::pdf`] at `wi`.
    pub fn sample(&self, u: [f64; 4]) -> Option<BcsdfSample> {
        let Drawn { wi, sin_i, cos_i, phi, lobe } = self.draw(u)?;
        // The same evaluation `eval_pdf(wi)` makes, from the angles just drawn; at a pole wi has
        // no azimuth left to recover, so there it is evaluated as `pdf(wi)` will see it.
        let (value, pdf) = if cos_i > 0.0 {
            self.eval_pdf_at(sin_i, cos_i, phi)
        } else {
            self.eval_pdf(wi)
        };
        if !(pdf > 0.0) || !pdf.is_finite() || !value.is_finite() {
            return None;
        }
        Some(BcsdfSample { wi, value, pdf, lobe })
    }

    /// R's cone offset and its spread at a φ cell, between the two rows as the lobes' values are.
    fn r_offset(&self, cell: table::PhiCell) -> [f64; 2] {
        let (a, b) = (self.rows[0].r_offset_at(cell), self.rows[1].r_offset_at(cell));
        std::array::from_fn(|i| self.weight[0] * a[i] + self.weight[1] * b[i])
    }

    /// The conditioning direction's longitudinal angle as (sin, cos).
    pub fn theta_o(&self) -> (f64, f64) {
        (self.wo.sin_o, self.wo.cos_o)
    }
}

impl LobeSum for FurFrame<'_> {
    fn conditioning(&self) -> &Conditioning {
        &self.wo
    }

    fn energies(&self) -> [Rgb; LOBE_COUNT] {
        self.energy
    }

    fn evaluate(&self, sin_i: f64, cos_i: f64, phi: f64) -> ([Rgb; LOBE_COUNT], f64) {
        let cell = self.bcsdf.table.phi_cell(phi);
        let (v0, v1) = (self.rows[0].at(cell), self.rows[1].at(cell));
        let [w0, w1] = self.weight;
        // R's cone offset and spread come with the interpolated point, as `r_offset` reads them.
        let m = self.long.eval(sin_i, cos_i, phi, [R_OFFSET, R_SPREAD].map(|i| w0 * v0[i] + w1 * v1[i]));
        let [q0, q1] = self.pdf_weight;
        let mut value = [Rgb::ZERO; LOBE_COUNT];
        let mut pdf = 0.0;
        for j in 0..3 {
            value[j] = Rgb(std::array::from_fn(|c| m[j] * (w0 * v0[3 * j + c] + w1 * v1[3 * j + c])));
            pdf += m[j] * (q0 * v0[3 * TABULATED + j] + q1 * v1[3 * TABULATED + j]);
        }
        // The scattered lobes' latitudes belong to each row (they follow the light's history):
        // the first walk's part with the table's φ term, the part that scattered again uniform.
        for (r, (v, (w, q))) in [(v0, (w0, q0)), (v1, (w1, q1))].into_iter().enumerate() {
            let row = self.rows[r];
            let Some(lat) = row.scattered.as_ref() else { continue };
            if w == 0.0 && q == 0.0 {
                continue;
            }
            let (first, later) = lat.both(sin_i, phi);
            let later = later / TAU;
            for j in 3..TABULATED {
                value[j] += Rgb(std::array::from_fn(|c| w * (first * v[3 * j + c] + later * row.later_energy[j - 3].0[c])));
                pdf += q * (first * v[3 * TABULATED + j] + later * row.later_mass[j - 3]);
            }
        }
        let res = LOBE_COUNT - 1;
        value[res] = self.energy[res] * (m[res] / TAU);
        pdf += m[res] * (q0 * self.rows[0].mass[res] + q1 * self.rows[1].mass[res]) / TAU;
        (value, pdf)
    }
}

impl Bcsdf for FurBcsdf {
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
