//! Numerical stress of every numerical component (issue 14, part 1): random evaluations over each
//! component's domain and its edges, counted per failure kind, with the worst relative
//! discrepancy and the exact input that produced it.
//!
//! Invariant: a run is a pure function of `(component, count, seed)`. Case `i` of a component is
//! drawn from its own stream `Rng::for_stream(seed ^ component salt, i / CHUNK)`, chunks are
//! merged in index order, so the table is the same for any thread count. Every case is a flat
//! `Vec<f64>`; its bit patterns (`--replay name:hex,hex,...`) reproduce it exactly.
//!
//! `cargo run --release -p tests --bin stress -- --count N --seed S`; `tests/tests/stress.rs`
//! runs the same code at a small count.

pub mod aggregated;
pub mod direct;
pub mod fur;
pub mod geometry;
pub mod kernel;
pub mod medulla;

use bcsdf::sampling::Rng;
use std::fmt::Write as _;

/// Cases per random stream (and per rayon task).
pub const CHUNK: u64 = 1024;

/// What one component counts. Every field but `evaluations` is a failure count.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    pub evaluations: u64,
    pub nan: u64,
    pub inf: u64,
    pub negative: u64,
    /// Energy (albedo, ∫pdf, A_d) above 1 + ε.
    pub energy: u64,
    /// Sample weight ≠ f·cos/pdf re-evaluated at the sampled direction.
    pub weight: u64,
    /// Sampled pdf ≠ pdf re-evaluated (or a sample where the pdf is 0).
    pub pdf: u64,
    /// Component-specific mismatches (named by [`Component::other_name`]): SIMD vs portable,
    /// hit/miss or t against the reference, range or monotonicity violations.
    pub other: u64,
    /// Cases whose answer is ill-conditioned (e.g. a ray tangent to a cylinder within rounding):
    /// checked for NaN/Inf only, not against the reference. Not a failure.
    pub ambiguous: u64,
    /// Worst relative discrepancy seen (e.g. |t − t_ref| / t_ref) and the case.
    pub worst: f64,
    pub worst_case: Vec<f64>,
    /// The first failing case and why.
    pub first_failure: Option<(String, Vec<f64>)>,
}

impl Tally {
    pub fn failures(&self) -> u64 {
        self.nan + self.inf + self.negative + self.energy + self.weight + self.pdf + self.other
    }

    fn merge(&mut self, o: Tally) {
        self.evaluations += o.evaluations;
        self.nan += o.nan;
        self.inf += o.inf;
        self.negative += o.negative;
        self.energy += o.energy;
        self.weight += o.weight;
        self.pdf += o.pdf;
        self.other += o.other;
        self.ambiguous += o.ambiguous;
        if o.worst > self.worst {
            self.worst = o.worst;
            self.worst_case = o.worst_case;
        }
        if self.first_failure.is_none() {
            self.first_failure = o.first_failure;
        }
    }
}

/// The running record of one case: checks report into it.
#[derive(Debug)]
pub struct Check<'a> {
    pub tally: &'a mut Tally,
    pub case: &'a [f64],
    /// Print every check (replay mode).
    pub verbose: bool,
}

/// Failure kinds a check can report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Energy,
    Weight,
    Pdf,
    Other,
}

impl Check<'_> {
    fn fail(&mut self, what: String) {
        if self.verbose || std::env::var_os("STRESS_LOG").is_some() {
            eprintln!("FAIL {what}  {}", encode("case", self.case));
        }
        if self.tally.first_failure.is_none() {
            self.tally.first_failure = Some((what, self.case.to_vec()));
        }
    }

    /// A value that must be finite and ≥ 0.
    pub fn value(&mut self, what: &str, v: f64) -> bool {
        if self.verbose {
            eprintln!("  {what} = {v:e}");
        }
        if v.is_nan() {
            self.tally.nan += 1;
        } else if v.is_infinite() {
            self.tally.inf += 1;
        } else if v < 0.0 {
            self.tally.negative += 1;
        } else {
            return true;
        }
        self.fail(format!("{what} = {v}"));
        false
    }

    /// A value that must be finite (any sign).
    pub fn finite(&mut self, what: &str, v: f64) -> bool {
        if v.is_finite() {
            return true;
        }
        if v.is_nan() { self.tally.nan += 1 } else { self.tally.inf += 1 }
        self.fail(format!("{what} = {v}"));
        false
    }

    /// A condition that must hold.
    pub fn ensure(&mut self, kind: Kind, ok: bool, what: impl FnOnce() -> String) -> bool {
        if ok {
            return true;
        }
        match kind {
            Kind::Energy => self.tally.energy += 1,
            Kind::Weight => self.tally.weight += 1,
            Kind::Pdf => self.tally.pdf += 1,
            Kind::Other => self.tally.other += 1,
        }
        let w = what();
        self.fail(w);
        false
    }

    /// Records a relative discrepancy; `tol` is its bound (the failure is counted as `kind`).
    pub fn relative(&mut self, kind: Kind, what: &str, got: f64, want: f64, floor: f64, tol: f64) -> bool {
        let rel = (got - want).abs() / want.abs().max(floor);
        let rel = if rel.is_nan() { f64::INFINITY } else { rel };
        self.discrepancy(rel);
        if self.verbose {
            eprintln!("  {what}: {got:e} vs {want:e} (relative {rel:.3e}, bound {tol:e})");
        }
        self.ensure(kind, rel <= tol, || format!("{what}: {got:e} vs {want:e} (relative {rel:.3e} > {tol:e})"))
    }

    /// Records a discrepancy for the "worst" column without a bound.
    pub fn discrepancy(&mut self, rel: f64) {
        if rel > self.tally.worst {
            self.tally.worst = rel;
            self.tally.worst_case = self.case.to_vec();
        }
    }
}

/// One numerical component under stress.
pub trait Component: Sync {
    /// Name on the command line and in the table.
    fn name(&self) -> &'static str;
    /// What the component's `other` column counts.
    fn other_name(&self) -> &'static str;
    /// Which columns apply (the others print as n/a): energy, weight, pdf.
    fn applies(&self) -> [bool; 3];
    /// One case from the component's distribution (domain and edges).
    fn generate(&self, rng: &mut Rng) -> Vec<f64>;
    /// Runs every check of one case. `case` may come from `--replay` and must be checked for
    /// length by the implementation (a short case is padded with zeros by [`run_case`]).
    fn check(&self, case: &[f64], c: &mut Check<'_>);
    /// Number of values in a case.
    fn arity(&self) -> usize;
    /// How many leading values of a case describe a material (the fiber parameters) that
    /// [`run`] may share among a block of consecutive cases (`per_material`); 0: none.
    fn material_len(&self) -> usize {
        0
    }
}

/// All components, in table order.
pub fn components() -> Vec<Box<dyn Component>> {
    vec![
        Box::new(fur::FurStress),
        Box::new(aggregated::AggregatedStress),
        Box::new(kernel::KernelStress::new()),
        Box::new(geometry::SegmentStress),
        Box::new(geometry::SphereStress),
        Box::new(direct::DirectStress),
        Box::new(medulla::MedullaStress),
    ]
}

fn salt(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// Runs `count` cases of `comp` with `seed` (in parallel on the current rayon pool); `progress`
/// is called with the number of cases of each finished chunk. With `per_material` > 1, blocks of
/// that many consecutive cases share the material values of the block's first draw (its own
/// random stream, so the cases do not depend on the chunking): a fur material's tables are then
/// built once per block instead of once per case, and 10⁸ cases fit in a run (over
/// count / per_material materials). Every case still carries its full input and replays alone.
pub fn run(comp: &dyn Component, count: u64, seed: u64, per_material: u64, progress: &(dyn Fn(u64) + Sync)) -> Tally {
    use rayon::prelude::*;
    let chunks = count.div_ceil(CHUNK);
    let s = seed ^ salt(comp.name());
    let m = comp.material_len();
    let per_material = per_material.max(1);
    let parts: Vec<Tally> = (0..chunks)
        .into_par_iter()
        .map(|k| {
            let mut rng = Rng::for_stream(s, k);
            let mut t = Tally::default();
            let n = CHUNK.min(count - k * CHUNK);
            let mut material: Option<(u64, Vec<f64>)> = None;
            for j in 0..n {
                let mut case = comp.generate(&mut rng);
                if per_material > 1 && m > 0 {
                    let block = (k * CHUNK + j) / per_material;
                    if material.as_ref().is_none_or(|(b, _)| *b != block) {
                        let mut mrng = Rng::for_stream(s ^ MATERIAL_SALT, block);
                        material = Some((block, comp.generate(&mut mrng)[..m].to_vec()));
                    }
                    if let Some((_, v)) = &material {
                        case[..m].copy_from_slice(v);
                    }
                }
                run_case(comp, &case, &mut t, false);
            }
            progress(n);
            t
        })
        .collect();
    let mut total = Tally::default();
    for p in parts {
        total.merge(p);
    }
    total
}

/// Salt of the material streams of [`run`]'s blocks.
const MATERIAL_SALT: u64 = 0x6d61_7465_7269_616c;

/// Checks one case into `t`.
pub fn run_case(comp: &dyn Component, case: &[f64], t: &mut Tally, verbose: bool) {
    let mut padded;
    let case = if case.len() < comp.arity() {
        padded = case.to_vec();
        padded.resize(comp.arity(), 0.0);
        &padded[..]
    } else {
        case
    };
    t.evaluations += 1;
    let mut c = Check { tally: t, case, verbose };
    // A panic is a failure of the case, not the end of the run.
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| comp.check(case, &mut c)));
    if let Err(e) = r {
        let msg = e.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| e.downcast_ref::<String>().cloned()).unwrap_or_default();
        t.other += 1;
        if t.first_failure.is_none() {
            t.first_failure = Some((format!("panic: {msg}"), case.to_vec()));
        }
    }
}

/// A case as its exact bit patterns: `name:hex,hex,...`.
pub fn encode(name: &str, case: &[f64]) -> String {
    let hex: Vec<String> = case.iter().map(|v| format!("{:016x}", v.to_bits())).collect();
    format!("{name}:{}", hex.join(","))
}

/// Inverse of [`encode`].
pub fn decode(s: &str) -> Result<(String, Vec<f64>), String> {
    let (name, rest) = s.split_once(':').ok_or_else(|| format!("replay `{s}` is not NAME:HEX,HEX,..."))?;
    let case = rest
        .split(',')
        .filter(|h| !h.is_empty())
        .map(|h| u64::from_str_radix(h.trim(), 16).map(f64::from_bits).map_err(|e| format!("bad hex `{h}`: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((name.to_string(), case))
}

/// The table of one component (Markdown).
pub fn table(comp: &dyn Component, t: &Tally) -> String {
    let [e, w, p] = comp.applies();
    let na = |on: bool, v: u64| if on { v.to_string() } else { "n/a".into() };
    let mut s = String::new();
    let _ = writeln!(s, "#### {}\n", comp.name());
    let _ = writeln!(s, "| evaluations | NaN | Inf | negative | energy > 1 + ε | weight ≠ f·cos/pdf | pdf ≠ sampled pdf | {} | ill-conditioned (not compared) |", comp.other_name());
    let _ = writeln!(s, "|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let _ = writeln!(
        s,
        "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        t.evaluations,
        t.nan,
        t.inf,
        t.negative,
        na(e, t.energy),
        na(w, t.weight),
        na(p, t.pdf),
        t.other,
        t.ambiguous
    );
    let _ = writeln!(s, "\nworst relative discrepancy {:.3e}", t.worst);
    if !t.worst_case.is_empty() {
        let _ = writeln!(s, "  replay: `--replay {}`", encode(comp.name(), &t.worst_case));
    }
    if let Some((why, case)) = &t.first_failure {
        let _ = writeln!(s, "first failure: {why}\n  replay: `--replay {}`", encode(comp.name(), case));
    }
    s
}

/// Small helpers for generators.
pub mod draw {
    use bcsdf::sampling::Rng;

    /// Uniform in [lo, hi].
    pub fn range(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
        lo + rng.uniform() * (hi - lo)
    }

    /// With probability `p`, one of `edges`; otherwise `otherwise` (drawn first, so callers may
    /// draw it from the same `rng`).
    pub fn pick(otherwise: f64, rng: &mut Rng, p: f64, edges: &[f64]) -> f64 {
        if rng.uniform() < p { edges[rng.below(edges.len() as u64) as usize] } else { otherwise }
    }

    /// Log-uniform in [lo, hi] (lo > 0).
    pub fn log_range(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
        (lo.ln() + rng.uniform() * (hi.ln() - lo.ln())).exp()
    }

    /// sin θ: uniform, or one of the poles and near-poles.
    pub fn sin_theta(rng: &mut Rng, p_edge: f64) -> f64 {
        let edges = [1.0, -1.0, 1.0 - 1e-15, -1.0 + 1e-15, 1.0 - 1e-9, -1.0 + 1e-9, 0.0];
        pick(2.0 * rng.uniform() - 1.0, rng, p_edge, &edges)
    }
}

/// A unit direction from sin θ and φ (fiber frame, tangent +x).
pub fn dir(sin_t: f64, phi: f64) -> bcsdf::Vec3 {
    let c = bcsdf::math::safe_sqrt(1.0 - sin_t * sin_t);
    bcsdf::Vec3::new(sin_t, c * phi.cos(), c * phi.sin())
}
