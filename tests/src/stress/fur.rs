//! `FurBcsdf`: prepare, albedo, eval, pdf, sample and weight over the valid parameter ranges,
//! the training domain and their edges, at and near the poles.

use super::{dir, draw, Check, Component, Kind};
use bcsdf::math::{Rgb, TAU};
use bcsdf::params::{MIN_ROUGHNESS, PARAM_SPECS};
use bcsdf::sampling::{Rng, ONE_MINUS_EPSILON};
use bcsdf::{Bcsdf, FiberParams, FurBcsdf};

/// Energy bound: the lobe energies of one offset node sum to exactly 1 for a lossless fiber (the
/// residual lobe closes the sum), so only rounding of a few dozen terms separates the albedo from
/// ≤ 1: 1e-12 is ~5000 ulps of 1.
pub const ENERGY_EPS: f64 = 1e-12;
/// Sample value and pdf are recomputed by the same deterministic code from a fresh `prepare`:
/// any difference beyond rounding noise (there should be none) is a bug. A sample's own pdf and a
/// fresh evaluation at its direction agree to the lobes' conditioning instead
/// (`bcsdf::fur::resample_tolerance`, which `regression_fur_sample_pdf_at_the_smallest_roughness`
/// replays a case of).
pub use bcsdf::fur::{SAME_CODE_TOLERANCE as SAME_CODE_TOL, resample_tolerance as resample_tol};

/// Case: κ, η, α, β_m, β_n, σ_c,a (r, g, b), σ_m,a, σ_m,s, g, l, sin θ_o, φ_o, sin θ_i, φ_i, u₀..u₃, h.
#[derive(Debug)]
pub struct FurStress;

const EDGES: [&[f64]; 10] = [
    &[0.0, 0.5, 0.95, 0.999],
    &[1.0001, 1.4, 1.7, 3.0],
    &[-0.5, 0.0, 0.15, 0.5],
    &[MIN_ROUGHNESS, 0.05, 1.5],
    &[MIN_ROUGHNESS, 0.05, 1.5],
    &[0.0, 4.0, 1e4],
    &[0.0, 2.0, 1e4],
    &[0.0, 10.0, 1e4],
    &[0.0, 0.95, 0.99],
    &[0.01, 0.2, 2.0, 20.0],
];

/// One parameter `k` (index into [`PARAM_SPECS`]): domain, valid range, or an edge.
pub fn draw_param(rng: &mut Rng, k: usize) -> f64 {
    let s = &PARAM_SPECS[k];
    let x = rng.uniform();
    if x < 0.15 {
        EDGES[k][rng.below(EDGES[k].len() as u64) as usize]
    } else if x < 0.6 {
        draw::range(rng, s.domain.0, s.domain.1)
    } else if s.valid.1 > 100.0 {
        // The absorption/scattering coefficients span 0 … 1e4: log-uniform above 1e-3.
        draw::log_range(rng, 1e-3, s.valid.1)
    } else {
        draw::range(rng, s.valid.0, s.valid.1)
    }
}

/// Fiber parameters of a case (12 values: σ_c,a per channel).
pub fn draw_fiber(rng: &mut Rng) -> [f64; 12] {
    let mut v = [0.0; 12];
    let idx = [0, 1, 2, 3, 4, 5, 5, 5, 6, 7, 8, 9];
    for (x, &k) in v.iter_mut().zip(&idx) {
        *x = draw_param(rng, k);
    }
    v
}

pub fn fiber_of(v: &[f64]) -> Result<FiberParams, bcsdf::ParamError> {
    FiberParams::new(v[0], v[1], v[2], v[3], v[4], Rgb::new(v[5], v[6], v[7]), v[8], v[9], v[10], v[11])
}

/// The fur BCSDF of `p` and of its lossless twin, from `v`'s 12 material values: the last pair
/// built on this thread when the values are bit-identical (the tables a material builds lazily,
/// ≈ 1 ms a row, are then shared by a block of cases: [`super::run`]'s `per_material`), else new.
/// The result is the same either way: a table row is a pure function of the material and θ.
pub fn fur_of(v: &[f64], p: FiberParams) -> std::rc::Rc<(FurBcsdf, FurBcsdf)> {
    use std::cell::RefCell;
    use std::rc::Rc;
    thread_local! {
        static LAST: RefCell<Option<([u64; 12], Rc<(FurBcsdf, FurBcsdf)>)>> = const { RefCell::new(None) };
    }
    let key: [u64; 12] = std::array::from_fn(|i| v[i].to_bits());
    LAST.with(|last| {
        let mut last = last.borrow_mut();
        match &*last {
            Some((k, f)) if *k == key => f.clone(),
            _ => {
                let f = Rc::new((FurBcsdf::new(p), FurBcsdf::new(p.lossless())));
                *last = Some((key, f.clone()));
                f
            }
        }
    })
}

/// A uniform number with edges 0 and 1 − ε/2.
pub fn draw_u(rng: &mut Rng) -> f64 {
    draw::pick(rng.uniform(), rng, 0.05, &[0.0, ONE_MINUS_EPSILON, 0.5])
}

impl Component for FurStress {
    fn name(&self) -> &'static str {
        "FurBcsdf"
    }
    fn other_name(&self) -> &'static str {
        "lossless albedo ≠ 1, bad sample"
    }
    fn applies(&self) -> [bool; 3] {
        [true, true, true]
    }
    fn arity(&self) -> usize {
        21
    }
    fn material_len(&self) -> usize {
        12
    }
    fn generate(&self, rng: &mut Rng) -> Vec<f64> {
        let mut v = draw_fiber(rng).to_vec();
        v.push(draw::sin_theta(rng, 0.1));
        v.push(TAU * rng.uniform());
        v.push(draw::sin_theta(rng, 0.1));
        v.push(TAU * rng.uniform());
        for _ in 0..4 {
            v.push(draw_u(rng));
        }
        v.push(draw::pick(2.0 * rng.uniform() - 1.0, rng, 0.3, &[-1.0, 1.0, -1.0 + 1e-15, 1.0 - 1e-15, 0.0]));
        v
    }
    fn check(&self, v: &[f64], c: &mut Check<'_>) {
        let p = match fiber_of(v) {
            Ok(p) => p,
            Err(e) => {
                c.ensure(Kind::Other, false, || format!("case is not a valid parameter set: {e}"));
                return;
            }
        };
        let pair = fur_of(v, p);
        let (f, lossless) = (&pair.0, &pair.1);
        let (wo, wi) = (dir(v[12], v[13]), dir(v[14], v[15]));
        let u = [v[16], v[17], v[18], v[19]];
        let frame = f.prepare(wo);
        let a = frame.albedo();
        for (ch, &x) in a.0.iter().enumerate() {
            if c.value("albedo", x) {
                c.ensure(Kind::Energy, x <= 1.0 + ENERGY_EPS, || format!("albedo[{ch}] = {x:e} > 1"));
            }
        }
        // Lossless: exactly 1 up to rounding (the residual lobe closes the energy).
        let l = lossless.prepare(wo).albedo();
        for &x in &l.0 {
            c.discrepancy((x - 1.0).abs());
            c.ensure(Kind::Other, (x - 1.0).abs() <= ENERGY_EPS, || format!("lossless albedo {x:e}"));
        }
        let (val, pdf) = frame.eval_pdf(wi);
        for &x in &val.0 {
            c.value("eval", x);
        }
        c.value("pdf", pdf);
        let e = f.energies_at(wo, v[20]);
        let mut total = Rgb::ZERO;
        for x in e {
            for &y in &x.0 {
                c.value("lobe energy at h", y);
            }
            total += x;
        }
        for &x in &total.0 {
            c.ensure(Kind::Energy, x <= 1.0 + ENERGY_EPS, || format!("energy at h {} = {x:e} > 1", v[20]));
        }
        if let Some((w, _)) = frame.sample_direction(u) {
            // A drawn direction must have positive density (else `sample` silently drops it).
            let (_, p2) = frame.eval_pdf(w);
            c.ensure(Kind::Pdf, !w.is_finite() || p2 > 0.0, || format!("sampled direction {w:?} has pdf {p2:e}"));
        }
        if let Some(s) = frame.sample(u) {
            c.ensure(Kind::Other, s.wi.is_finite() && (s.wi.length() - 1.0).abs() < 1e-9, || format!("sampled wi {:?}", s.wi));
            c.value("sample pdf", s.pdf);
            for &x in &s.value.0 {
                c.value("sample value", x);
            }
            let pdf2 = f.pdf(s.wi, wo);
            let tol = resample_tol(p.beta_m);
            c.relative(Kind::Pdf, "sampled pdf vs pdf", s.pdf, pdf2, 1e-300, tol);
            let w = s.weight();
            let f2 = f.eval(s.wi, wo);
            for ch in 0..3 {
                let want = f2.0[ch] / pdf2;
                if c.value("weight", w.0[ch]) {
                    c.relative(Kind::Weight, "weight vs f·cos/pdf", w.0[ch], want, 1e-300, tol);
                }
            }
        }
    }
}
