//! What the scattered lobes' shape would be with the exact exit: light that scattered in the
//! medulla is traced as the medulla tables' walks leave (at its next boundary hit, unrefracted:
//! `Boundary::ModelExit`), then followed through the real boundary by `fiber::follow_exit` with its
//! own exit point and direction (so its circulation is kept), and compared with the physical fiber.
//! Light that scatters in the medulla again on the way is either given the first exit's
//! distribution (renewal, the escape factor's assumption) or spread uniformly in φ.
//! `docs/single-fiber-model.md`, "Where the error is".
//!
//!     cargo run --release -p simulator --example exit_oracle -- PRESET THETA_DEG [FIBER_OVERRIDES]
//!
//! The fiber must be untilted (`alpha=0` among the overrides). Green channel, 2²¹ photons per
//! side, marginals on 32 sin θ and 36 φ bins. With `ORACLE_DETAIL=1` it also prints, per |h| bin
//! of the entry offset, TT^s and TRT^s of the physical fiber against the model's, and, per |b|
//! and |z| bin of where the scattered light first meets the boundary, the physical fiber's
//! arrival marginals and the share of it that gets out, the same share per 30° bin of the
//! direction it leaves the medulla in and per quarter of |b| ("The first walk's escape by
//! azimuth"), and in 12 bins of φ what leaves the physical fiber after scattering again, what
//! leaves from the first walk, and the model's TT^s + TRT^s ("The escape by entry offset, the
//! walks' absorption and the tilted boundary").

use bcsdf::math::{PI, TAU, wrap_angle};
use bcsdf::sampling::Rng;
use bcsdf::{Lobe, Vec3};
use simulator::fiber::{Boundary, Outcome, follow_exit, trace};
use simulator::fiber::compare::shape_rel_l2;

const SIN_BINS: usize = 32;
const PHI_BINS: usize = 36;
const GREEN: usize = 1;

/// sin θ and φ marginals, one scalar channel.
#[derive(Default)]
struct Marginals {
    sin: Vec<f64>,
    phi: Vec<f64>,
}

impl Marginals {
    fn new() -> Self {
        Self { sin: vec![0.0; SIN_BINS], phi: vec![0.0; PHI_BINS] }
    }
    fn add(&mut self, d: Vec3, w: f64) {
        let s = d.x.clamp(-1.0, 1.0);
        let phi = wrap_angle(d.z.atan2(d.y));
        self.sin[(((s + 1.0) * 0.5 * SIN_BINS as f64) as usize).min(SIN_BINS - 1)] += w;
        self.phi[(((phi + PI) / TAU * PHI_BINS as f64) as usize).min(PHI_BINS - 1)] += w;
    }
    /// Shape errors (sin θ, φ) against `reference`.
    fn against(&self, reference: &Marginals) -> (f64, f64) {
        let rgb = |v: &[f64]| v.iter().map(|&x| bcsdf::Rgb::splat(x)).collect::<Vec<_>>();
        (shape_rel_l2(&rgb(&self.sin), &rgb(&reference.sin)).0[0], shape_rel_l2(&rgb(&self.phi), &rgb(&reference.phi)).0[0])
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(preset), Some(theta)) = (args.get(1), args.get(2)) else {
        anyhow::bail!("usage: exit_oracle PRESET THETA_DEG [FIBER_OVERRIDES]");
    };
    let p = simulator::cli::fiber_params(preset, args.get(3).map(String::as_str))?;
    anyhow::ensure!(p.alpha == 0.0, "the exact exit is followed for an untilted fiber: add alpha=0 to the overrides");
    let theta_i = theta.parse::<f64>()?.to_radians();
    let photons = 1u64 << 21;
    let mut fixups = 0;
    let scattered = |l: Lobe| matches!(l, Lobe::TTs | Lobe::TRTs);

    let mut physical = Marginals::new();
    const NH: usize = 16;
    let (mut by_h, mut count_h) = (vec![[0.0f64; 2]; NH], vec![0.0f64; NH]);
    let mut rng = Rng::for_stream(5, 0);
    for _ in 0..photons {
        let h = 2.0 * rng.uniform() - 1.0;
        let k = ((h.abs() * NH as f64) as usize).min(NH - 1);
        count_h[k] += 1.0;
        if let Outcome::Exit(e) = trace(&p, Boundary::Cuticle, theta_i, h, &mut rng, &mut fixups) {
            if scattered(e.lobe) {
                physical.add(e.dir, e.weight.0[GREEN]);
                by_h[k][if e.lobe == Lobe::TTs { 0 } else { 1 }] += e.weight.0[GREEN];
            }
        }
    }
    if std::env::var_os("ORACLE_DETAIL").is_some() {
        let model = bcsdf::FurBcsdf::new(p);
        let wo = Vec3::new(-theta_i.sin(), 0.0, theta_i.cos());
        let (mut pm, mut mm) = ([0.0; 2], [0.0; 2]);
        for k in 0..NH {
            let m: [f64; 2] = (0..8).fold([0.0; 2], |acc, j| {
                let e = model.energies_at(wo, (k as f64 + (j as f64 + 0.5) / 8.0) / NH as f64);
                [acc[0] + e[3].0[GREEN] / 8.0, acc[1] + e[4].0[GREEN] / 8.0]
            });
            let ph = [by_h[k][0] / count_h[k], by_h[k][1] / count_h[k]];
            (0..2).for_each(|i| { pm[i] += ph[i] / NH as f64; mm[i] += m[i] / NH as f64; });
            println!("|h| bin {k:2}: TT^s physical {:.4} model {:.4} ({:+.1} %), TRT^s physical {:.4} model {:.4}", ph[0], m[0], (m[0] / ph[0] - 1.0) * 100.0, ph[1], m[1]);
        }
        println!("mean: TT^s physical {:.4} model {:.4}, TRT^s physical {:.4} model {:.4}", pm[0], mm[0], pm[1], mm[1]);
    }
    let (mut unrefracted, mut exact) = (Marginals::new(), Marginals::new());
    let (mut first, mut again) = (0.0, 0.0);
    // Diagnostic: per (|b|, |z|) cell of the first exit (b the projected impact parameter in medulla
    // radii), the arrival weight at the boundary and what of it leaves.
    const NB: usize = 16;
    let mut arrival = vec![0.0; NB * NB];
    let mut leaving = vec![0.0; NB * NB];
    // The same per (φ of the exit from the medulla, 12 bins of 30°; |b|, 4 bins).
    let (mut arrival_phi, mut leaving_phi) = (vec![0.0; 48], vec![0.0; 48]);
    let mut rng = Rng::for_stream(6, 0);
    for _ in 0..photons {
        let h = 2.0 * rng.uniform() - 1.0;
        let Outcome::Exit(e) = trace(&p, Boundary::ModelExit, theta_i, h, &mut rng, &mut fixups) else { continue };
        if !scattered(e.lobe) {
            continue;
        }
        unrefracted.add(e.dir, e.weight.0[GREEN]);
        first += e.weight.0[GREEN];
        let planar = (e.dir.y * e.dir.y + e.dir.z * e.dir.z).sqrt().max(1e-12);
        let b = ((e.pos.y * e.dir.z - e.pos.z * e.dir.y).abs() / planar / p.kappa).min(0.999999);
        let cell = ((b * NB as f64) as usize).min(NB - 1) * NB + ((e.dir.x.abs() * NB as f64) as usize).min(NB - 1);
        arrival[cell] += e.weight.0[GREEN];
        let mut out = 0.0;
        again += follow_exit(&p, &e, |d, w| { out += w.0[GREEN]; exact.add(d, w.0[GREEN]) }).0[GREEN];
        leaving[cell] += out;
        let phi = e.dir.z.atan2(e.dir.y);
        let pc = (((phi + std::f64::consts::PI) / (std::f64::consts::PI / 6.0)) as usize).min(11) * 4 + ((b * 4.0) as usize).min(3);
        arrival_phi[pc] += e.weight.0[GREEN];
        leaving_phi[pc] += out;
    }
    if std::env::var_os("ORACLE_DETAIL").is_some() {
        let tot: f64 = arrival.iter().sum();
        let bm: Vec<String> = (0..NB).map(|ib| format!("{:.4}", arrival[ib * NB..(ib + 1) * NB].iter().sum::<f64>() / tot)).collect();
        let zm: Vec<String> = (0..NB).map(|iz| format!("{:.4}", (0..NB).map(|ib| arrival[ib * NB + iz]).sum::<f64>() / tot)).collect();
        let rb: Vec<String> = (0..NB).map(|ib| { let a: f64 = arrival[ib * NB..(ib + 1) * NB].iter().sum(); let l: f64 = leaving[ib * NB..(ib + 1) * NB].iter().sum(); format!("{:.3}", if a > 0.0 { l / a } else { 0.0 }) }).collect();
        println!("arrival b marginal: {}", bm.join(" "));
        println!("arrival z marginal: {}", zm.join(" "));
        println!("leaving/arrival by b: {}", rb.join(" "));
        println!("leaving/arrival total: {:.4}", leaving.iter().sum::<f64>() / tot);
        for ib in 0..4 {
            let r: Vec<String> = (0..12).map(|k| { let (a, l) = (arrival_phi[k * 4 + ib], leaving_phi[k * 4 + ib]); format!("{:.3}", if a > 0.0 { l / a } else { 0.0 }) }).collect();
            let a: Vec<String> = (0..12).map(|k| format!("{:.4}", arrival_phi[k * 4 + ib] / tot)).collect();
            println!("|b| quarter {ib}: arrival by φ {}; leaving/arrival by φ {}", a.join(" "), r.join(" "));
        }
    }
    if std::env::var_os("ORACLE_DETAIL").is_some() {
        // What leaves after scattering again, in φ: the physical fiber's scattered light less
        // the first walk's (followed exactly), per photon, 12 bins of 30° from φ = −180°.
        let per = |v: &[f64]| (0..12).map(|k| v[k * 3..k * 3 + 3].iter().sum::<f64>() / photons as f64).collect::<Vec<_>>();
        let (total, first_walk) = (per(&physical.phi), per(&exact.phi));
        let later: Vec<String> = total.iter().zip(&first_walk).map(|(t, f)| format!("{:.4}", t - f)).collect();
        println!("later generations by φ (30° bins from −180°): {}", later.join(" "));
        println!("first walk by φ: {}", first_walk.iter().map(|f| format!("{f:.4}")).collect::<Vec<_>>().join(" "));
        // The model's TT^s + TRT^s in the same bins, per incident photon (∫ S cos θ dω).
        let fiber_model = bcsdf::FurBcsdf::new(p);
        let frame = fiber_model.prepare(Vec3::new(theta_i.sin(), theta_i.cos(), 0.0));
        let (n_sin, n_phi) = (200, 360);
        let mut model = [0.0; 12];
        for i in 0..n_sin {
            let s = -1.0 + (i as f64 + 0.5) * 2.0 / n_sin as f64;
            let c = (1.0 - s * s).sqrt();
            for j in 0..n_phi {
                let phi = -PI + (j as f64 + 0.5) * TAU / n_phi as f64;
                let l = frame.lobes(Vec3::new(s, c * phi.cos(), c * phi.sin()));
                model[j * 12 / n_phi] += (l.value[Lobe::TTs as usize].0[GREEN] + l.value[Lobe::TRTs as usize].0[GREEN]) * (2.0 / n_sin as f64) * (TAU / n_phi as f64);
            }
        }
        println!("model, both parts, by φ: {}", model.iter().map(|f| format!("{f:.4}")).collect::<Vec<_>>().join(" "));
    }
    // Re-scattered light spread uniformly in φ instead: the share B of what leaves.
    let b = again / first;
    let total: f64 = exact.phi.iter().sum();
    let uniform = Marginals {
        sin: exact.sin.clone(),
        phi: exact.phi.iter().map(|v| (1.0 - b) * v / total + b / PHI_BINS as f64).collect(),
    };
    let (u, x, y) = (unrefracted.against(&physical), exact.against(&physical), uniform.against(&physical));
    let per = |m: &Marginals| m.phi.iter().sum::<f64>() / photons as f64;
    println!(
        "{preset} θ_i {theta}°: per photon (G), scattered light leaving the physical fiber {:.4}; reaching the boundary at the first exit {:.4}, of which leaving at once or after reflections {:.4}, scattering in the medulla again {:.4}",
        per(&physical), first / photons as f64, per(&exact), again / photons as f64
    );
    println!(
        "{preset} θ_i {theta}°: shape of the scattered marginals against the physical fiber, sin θ / φ: unrefracted {:.3} / {:.3}; exact first exit, renewal {:.3} / {:.3}; re-scattered uniform in φ (B = {b:.3}) {:.3} / {:.3}",
        u.0, u.1, x.0, x.1, y.0, y.1
    );
    Ok(())
}
